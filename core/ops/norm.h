// (being written) norm ops.
#pragma once

#include "core/tensor.h"
