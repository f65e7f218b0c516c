// Grow-only thread-local scratch buffers (see workspace.h).
#include "core/kernels/workspace.h"

#include <cstdlib>
#include <new>

namespace kg::kernels_detail {
namespace {

struct Buffer {
  float* data = nullptr;
  size_t capacity = 0;
  ~Buffer() { std::free(data); }
};

thread_local Buffer tl_buffers[static_cast<int>(WorkspaceSlot::count)];

}  // namespace

float* workspace(WorkspaceSlot slot, size_t n) {
  Buffer& buf = tl_buffers[static_cast<int>(slot)];
  if (n > buf.capacity) {
    // Grow by at least 1.5x so a slowly increasing size does not reallocate on every call.
    size_t cap = buf.capacity + buf.capacity / 2;
    if (cap < n) cap = n;
    const size_t bytes = (cap * sizeof(float) + 63) / 64 * 64;
    void* p = std::aligned_alloc(64, bytes);
    if (!p) throw std::bad_alloc();
    std::free(buf.data);
    buf.data = static_cast<float*>(p);
    buf.capacity = cap;
  }
  return buf.data;
}

}  // namespace kg::kernels_detail
