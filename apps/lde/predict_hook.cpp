#include "predict_hook.hpp"

namespace lde::cli {

Predictor& model_predictor() {
  static Predictor predictor;  // function-local: safe to set from other static initialisers
  return predictor;
}

}  // namespace lde::cli
