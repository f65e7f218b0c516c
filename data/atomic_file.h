// Atomic output files for kg::data: the implementation lives in core/atomic_file.h (shared with checkpoints).
#pragma once

#include "core/atomic_file.h"

namespace kg::data {
using kg::read_text_file;
using kg::write_atomically;
using kg::write_text_atomically;
}  // namespace kg::data
