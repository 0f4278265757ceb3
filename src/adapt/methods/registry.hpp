#pragma once
// Private to adapt: each method's factory, defined in its own file of this folder.
#include <memory>

#include "lde/adapt/method.hpp"

namespace lde::adapt::methods {

std::unique_ptr<AdaptMethod> make_pretrained();
std::unique_ptr<AdaptMethod> make_adabn();
std::unique_ptr<AdaptMethod> make_st();
std::unique_ptr<AdaptMethod> make_st_once();
std::unique_ptr<AdaptMethod> make_sn();
std::unique_ptr<AdaptMethod> make_cpd();
std::unique_ptr<AdaptMethod> make_dota();
std::unique_ptr<AdaptMethod> make_cp4adaptation();
std::unique_ptr<AdaptMethod> make_lde();
std::unique_ptr<AdaptMethod> make_lde_full();
std::unique_ptr<AdaptMethod> make_upper_bound();

}  // namespace lde::adapt::methods
