// (being written) resample ops.
#pragma once

#include "core/tensor.h"
