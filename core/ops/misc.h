// (being written) misc ops.
#pragma once

#include "core/tensor.h"
