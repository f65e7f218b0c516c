// All tensor ops, for code outside core/ (and core/ops/*.cpp themselves). Include this, not the family headers.
#pragma once

#include "core/autograd/grad_mode.h"
#include "core/ops/elementwise.h"
#include "core/ops/reduce.h"
#include "core/ops/shape_ops.h"
#include "core/random.h"
#include "core/tensor.h"
