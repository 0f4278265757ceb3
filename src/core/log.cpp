#include "lde/core/log.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>

#include "lde/core/error.hpp"

namespace lde {

spdlog::logger& log() {
  static const std::shared_ptr<spdlog::logger> logger = [] {
    auto l = spdlog::stderr_color_mt("lde");
    l->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
    l->set_level(spdlog::level::info);
    return l;
  }();
  return *logger;
}

void set_log_level(const std::string& level) {
  const auto parsed = spdlog::level::from_str(level);
  // from_str maps unknown names to "off"; only accept "off" when it was asked for.
  if (parsed == spdlog::level::off && level != "off") {
    throw UsageError("unknown log level '" + level + "' (trace, debug, info, warn, error, off)");
  }
  log().set_level(parsed);
}

}  // namespace lde
