// (being written) conv ops.
#pragma once

#include "core/tensor.h"
