// (being written) activation ops.
#pragma once

#include "core/tensor.h"
