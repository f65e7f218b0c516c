// All tensor ops, for code outside core/ (and core/ops/*.cpp themselves). Include this, not the family
// headers.
#pragma once

#include "core/autograd/grad_mode.h"
#include "core/ops/activation.h"
#include "core/ops/conv.h"
#include "core/ops/dropout.h"
#include "core/ops/edge_conv.h"
#include "core/ops/elementwise.h"
#include "core/ops/index_ops.h"
#include "core/ops/linalg.h"
#include "core/ops/norm.h"
#include "core/ops/pool.h"
#include "core/ops/reduce.h"
#include "core/ops/resample.h"
#include "core/ops/shape_ops.h"
#include "core/ops/sort.h"
#include "core/ops/sync_norm.h"
#include "core/random.h"
#include "core/tensor.h"
