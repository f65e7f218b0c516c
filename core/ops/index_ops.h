// (being written) index_ops ops.
#pragma once

#include "core/tensor.h"
