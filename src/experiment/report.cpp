#include "lde/experiment/report.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include "lde/core/error.hpp"
#include "lde/io/atomic_file.hpp"

namespace lde::experiment {

std::string html_escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const unsigned v = (static_cast<unsigned char>(in[i]) << 16) |
                       (static_cast<unsigned char>(in[i + 1]) << 8) |
                       static_cast<unsigned char>(in[i + 2]);
    out += k[(v >> 18) & 63];
    out += k[(v >> 12) & 63];
    out += k[(v >> 6) & 63];
    out += k[v & 63];
  }
  if (i < in.size()) {
    unsigned v = static_cast<unsigned char>(in[i]) << 16;
    if (i + 1 < in.size()) v |= static_cast<unsigned char>(in[i + 1]) << 8;
    out += k[(v >> 18) & 63];
    out += k[(v >> 12) & 63];
    out += i + 1 < in.size() ? k[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

std::string to_markdown(const Table& t) {
  std::string s = fmt::format("### Table {}: {}\n\n", t.id, t.title);
  // Markdown has no column spans: the group goes into each column's header.
  std::vector<std::string> header = t.columns;
  if (!t.groups.empty()) {
    std::size_t c = 1;
    for (const auto& [label, span] : t.groups) {
      for (int k = 0; k < span && c < header.size(); ++k, ++c) header[c] = label + " " + header[c];
    }
  }
  s += "|";
  for (const auto& h : header) s += " " + h + " |";
  s += "\n|";
  for (std::size_t c = 0; c < header.size(); ++c) s += c == 0 ? "---|" : "---:|";
  s += "\n";
  for (const auto& row : t.rows) {
    s += "|";
    for (const auto& cell : row) s += " " + cell + " |";
    s += "\n";
  }
  if (!t.note.empty()) s += "\n" + t.note + "\n";
  return s + "\n";
}

std::string to_html(const Table& t) {
  std::string s =
      fmt::format("<h3>Table {}: {}</h3>\n<table>\n", html_escape(t.id), html_escape(t.title));
  if (!t.groups.empty()) {
    s += "<tr><th></th>";
    for (const auto& [label, span] : t.groups)
      s += fmt::format("<th colspan=\"{}\">{}</th>", span, html_escape(label));
    s += "</tr>\n";
  }
  s += "<tr>";
  for (const auto& h : t.columns) s += "<th>" + html_escape(h) + "</th>";
  s += "</tr>\n";
  for (std::size_t r = 0; r < t.rows.size(); ++r) {
    const bool rule =
        std::find(t.rules_after.begin(), t.rules_after.end(), r) != t.rules_after.end();
    s += rule ? "<tr class=\"rule\">" : "<tr>";
    for (std::size_t c = 0; c < t.rows[r].size(); ++c) {
      std::string cell = html_escape(t.rows[r][c]);
      // **x** (best) and _x_ (second) as in the Markdown.
      if (cell.size() > 4 && cell.rfind("**", 0) == 0 && cell.substr(cell.size() - 2) == "**") {
        cell = "<b>" + cell.substr(2, cell.size() - 4) + "</b>";
      } else if (cell.size() > 2 && cell.front() == '_' && cell.back() == '_') {
        cell = "<u>" + cell.substr(1, cell.size() - 2) + "</u>";
      }
      s += (c == 0 ? "<td class=\"m\">" : "<td>") + cell + "</td>";
    }
    s += "</tr>\n";
  }
  s += "</table>\n";
  if (!t.note.empty()) s += "<p class=\"note\">" + html_escape(t.note) + "</p>\n";
  return s;
}

nlohmann::ordered_json to_json(const Table& t) {
  nlohmann::ordered_json j;
  j["id"] = t.id;
  j["title"] = t.title;
  nlohmann::ordered_json groups = nlohmann::ordered_json::array();
  for (const auto& [label, span] : t.groups) groups.push_back({{"label", label}, {"span", span}});
  j["groups"] = groups;
  j["columns"] = t.columns;
  j["rows"] = t.rows;
  j["note"] = t.note;
  return j;
}

std::string svg_line_plot(const std::string& title, const std::string& x_label,
                          const std::string& y_label, const std::vector<Series>& series) {
  static const char* colours[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd",
                                  "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
  const double W = 640, H = 360, L = 56, R = 150, T = 30, B = 44;
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : series) {
    for (const auto& [x, y] : s.points) {
      x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  }
  std::string svg = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" viewBox=\"0 0 {} {}\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<text x=\"{}\" y=\"18\" "
      "font-weight=\"bold\">{}</text>\n",
      W, H, W, H, L, html_escape(title));
  if (!std::isfinite(x0))
    return svg + fmt::format("<text x=\"{}\" y=\"{}\">no data yet</text></svg>\n", L, H / 2);
  if (x1 == x0) x1 = x0 + 1;
  y0 = std::floor(y0 / 5) * 5, y1 = std::ceil(y1 / 5) * 5;
  if (y1 <= y0) y1 = y0 + 5;
  const auto px = [&](double x) { return L + (x - x0) / (x1 - x0) * (W - L - R); };
  const auto py = [&](double y) { return H - B - (y - y0) / (y1 - y0) * (H - T - B); };
  svg += fmt::format(
      "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#444\"/>\n", L, T,
      W - L - R, H - T - B);
  const double ystep = (y1 - y0) > 30 ? 10 : 5;
  for (double y = y0; y <= y1 + 1e-9; y += ystep) {
    svg += fmt::format(
        "<line x1=\"{}\" x2=\"{}\" y1=\"{:.1f}\" y2=\"{:.1f}\" stroke=\"#ddd\"/>"
        "<text x=\"{}\" y=\"{:.1f}\" text-anchor=\"end\">{:g}</text>\n",
        L, W - R, py(y), py(y), L - 6, py(y) + 4, y);
  }
  const double xstep = std::max(1.0, std::round((x1 - x0) / 10));
  for (double x = x0; x <= x1 + 1e-9; x += xstep) {
    svg += fmt::format("<text x=\"{:.1f}\" y=\"{}\" text-anchor=\"middle\">{:g}</text>\n", px(x),
                       H - B + 16, x);
  }
  svg += fmt::format("<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>\n",
                     L + (W - L - R) / 2, H - 8, html_escape(x_label));
  svg += fmt::format(
      "<text x=\"14\" y=\"{}\" transform=\"rotate(-90 14 {})\" text-anchor=\"middle\">{}</text>\n",
      T + (H - T - B) / 2, T + (H - T - B) / 2, html_escape(y_label));
  for (std::size_t k = 0; k < series.size(); ++k) {
    const char* c = colours[k % 10];
    std::string pts;
    for (const auto& [x, y] : series[k].points) pts += fmt::format("{:.1f},{:.1f} ", px(x), py(y));
    svg += fmt::format("<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"2\" points=\"{}\"/>\n",
                       c, pts);
    for (const auto& [x, y] : series[k].points) {
      svg += fmt::format("<circle cx=\"{:.1f}\" cy=\"{:.1f}\" r=\"2.5\" fill=\"{}\"/>\n", px(x),
                         py(y), c);
    }
    const double ly = T + 14 + 18.0 * static_cast<double>(k);
    svg += fmt::format(
        "<line x1=\"{}\" x2=\"{}\" y1=\"{}\" y2=\"{}\" stroke=\"{}\" stroke-width=\"3\"/>"
        "<text x=\"{}\" y=\"{}\">{}</text>\n",
        W - R + 10, W - R + 30, ly, ly, c, W - R + 36, ly + 4, html_escape(series[k].name));
  }
  return svg + "</svg>\n";
}

void write_report(const ReportContent& c, const std::filesystem::path& path) {
  std::string h =
      "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n<title>" +
      html_escape(c.title) +
      "</title>\n<style>\n"
      "body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222;line-height:1.4}\n"
      "table{border-collapse:collapse;margin:0.5em 0 0.3em}\n"
      "th,td{border-bottom:1px solid #ccc;padding:3px "
      "9px;text-align:right;font-variant-numeric:tabular-nums}\n"
      "th{background:#f3f3f3;text-align:center} td.m{text-align:left}\n"
      "tr.rule td{border-bottom:2px solid #555}\n"
      ".note{font-size:90%;color:#555;max-width:60em}\n"
      "figure{display:inline-block;margin:0.5em;vertical-align:top} figure "
      "img{max-width:520px;border:1px solid #ccc}\n"
      "figcaption{font-size:90%;max-width:520px}\n"
      "</style></head><body>\n<h1>" +
      html_escape(c.title) + "</h1>\n" + c.intro_html + "\n";
  h += "<h2>Tables</h2>\n";
  for (const auto& t : c.tables) h += to_html(t);
  if (!c.plots.empty()) {
    h += "<h2>AP per epoch on the val split</h2>\n";
    for (const auto& p : c.plots) h += "<div>" + p + "</div>\n";
  }
  if (!c.figures.empty()) {
    h += "<h2>Detections on a test frame</h2>\n";
    for (const auto& f : c.figures) {
      std::ifstream in(f.png, std::ios::binary);
      if (!in) throw IoError(f.png.string(), "cannot read the picture for the report");
      std::stringstream ss;
      ss << in.rdbuf();
      h += "<figure><img alt=\"" + html_escape(f.caption) + "\" src=\"data:image/png;base64," +
           base64(ss.str()) + "\"><figcaption>" + html_escape(f.caption) +
           "</figcaption></figure>\n";
    }
  }
  h += "</body></html>\n";
  io::write_file_atomic(path, h);
}

}  // namespace lde::experiment
