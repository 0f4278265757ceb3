#pragma once

#include <spdlog/spdlog.h>

namespace lde {

/// The library's one logger ("lde"), writing to stderr. The library never prints otherwise.
spdlog::logger& log();

/// Sets the level of the library logger ("trace" ... "off"); throws UsageError for an unknown name.
void set_log_level(const std::string& level);

}  // namespace lde
