// (being written) pool ops.
#pragma once

#include "core/tensor.h"
