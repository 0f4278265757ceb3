#pragma once
// The experiment's outputs as people read them: tables (Markdown, and HTML in the report), AP
// curves as inline SVG, and one self-contained report.html (PNG pictures embedded as base64, no
// script, opens offline).

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

namespace lde::experiment {

struct Table {
  std::string id;     // "I", "II", ...
  std::string title;  // the paper's caption, shortened
  /// Column groups over the columns (e.g. "v2xsim · setup 1" spanning AP@0.3 and AP@0.5); empty:
  /// none. Each entry: label and how many columns it spans, covering every column after the first.
  std::vector<std::pair<std::string, int>> groups;
  std::vector<std::string> columns;
  std::vector<std::vector<std::string>> rows;
  /// Rows after which a rule is drawn (the paper separates pretrained and the full method).
  std::vector<std::size_t> rules_after;
  std::string note;  // below the table: protocol, what ↓ means, reduced splits
};

std::string to_markdown(const Table& t);
std::string to_html(const Table& t);
nlohmann::ordered_json to_json(const Table& t);

/// One line of a curve plot.
struct Series {
  std::string name;
  std::vector<std::pair<double, double>> points;  // (x, y)
};

/// A line plot as an inline SVG element (axes, ticks, legend).
std::string svg_line_plot(const std::string& title, const std::string& x_label,
                          const std::string& y_label, const std::vector<Series>& series);

struct Figure {
  std::string caption;
  std::filesystem::path png;  // embedded as base64
};

struct ReportContent {
  std::string title;
  std::string intro_html;  // config, machine, state of the run
  std::vector<Table> tables;
  std::vector<std::string> plots;  // inline SVG
  std::vector<Figure> figures;
};

/// Writes report.html atomically.
void write_report(const ReportContent& content, const std::filesystem::path& path);

/// RFC 4648 base64.
std::string base64(const std::string& bytes);
/// &, <, >, " escaped.
std::string html_escape(const std::string& s);

}  // namespace lde::experiment
