// (being written) linalg ops.
#pragma once

#include "core/tensor.h"
