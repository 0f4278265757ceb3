#pragma once
// The field lists (core/options.hpp) of the comm module's options: the sharing planner and the
// wireless channel. Include this where those structs are read or written through the schema
// (opt::from_json / opt::to_json / opt::from_yaml / lde::cli::add_fields).

#include <array>
#include <string_view>
#include <utility>

#include "lde/comm/channel.hpp"
#include "lde/comm/packet.hpp"
#include "lde/comm/sharing.hpp"
#include "lde/core/options.hpp"

namespace lde::comm {

constexpr std::array<std::pair<FeatureDtype, std::string_view>, 2> enum_names(FeatureDtype) {
  return {{{FeatureDtype::fp32, "fp32"}, {FeatureDtype::fp16, "fp16"}}};
}

void describe(opt::Fields<SharingOptions>& f);
void describe(opt::Fields<ChannelOptions>& f);

}  // namespace lde::comm
