#pragma once
// Precompiled header of lde_nn (and of everything that reuses it): LibTorch is by far the most
// expensive include of the project.
#include <torch/torch.h>
