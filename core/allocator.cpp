// Caching allocator: size classes with at most 1/8 rounding waste, free lists under one mutex.
#include "core/allocator.h"

#include <sys/mman.h>

#include <cstdlib>
#include <mutex>
#include <unordered_map>
#include <vector>

#include "core/check.h"

namespace kg {
namespace {

constexpr size_t kAlign = 64;
constexpr size_t kHugeThreshold = size_t{2} << 20;

struct State {
  std::mutex mu;
  std::unordered_map<size_t, std::vector<void*>> free_lists;
  AllocatorStats stats;
  bool caching = [] {
    const char* e = std::getenv("KG_NO_CACHING_ALLOCATOR");
    return !(e && e[0] == '1');
  }();
};

State& state() {
  static State* s = new State();  // leaked on purpose: tensors may be freed during static destruction
  return *s;
}

void* os_alloc(size_t size) {
  const size_t align = size >= kHugeThreshold ? kHugeThreshold : kAlign;
  void* p = nullptr;
  const int rc = posix_memalign(&p, align, size);
  KG_CHECK(rc == 0 && p != nullptr, "out of memory: could not allocate ", size, " bytes for a tensor");
  if (size >= kHugeThreshold) madvise(p, size, MADV_HUGEPAGE);
  return p;
}

void note_peak(AllocatorStats& st) {
  st.peak_in_use_bytes = std::max(st.peak_in_use_bytes, st.in_use_bytes);
  st.peak_reserved_bytes = std::max(st.peak_reserved_bytes, st.in_use_bytes + st.cached_bytes);
}

}  // namespace

size_t allocation_size_class(size_t nbytes) {
  if (nbytes <= kAlign) return kAlign;
  // Round up to 8 steps per power of two: waste below 12.5%, few distinct classes.
  size_t top = size_t{1} << (63 - __builtin_clzll(static_cast<unsigned long long>(nbytes)));
  size_t step = std::max(top / 8, kAlign);
  size_t r = (nbytes + step - 1) / step * step;
  return (r + kAlign - 1) / kAlign * kAlign;
}

void* allocate(size_t nbytes) {
  const size_t size = allocation_size_class(nbytes);
  State& s = state();
  {
    std::lock_guard<std::mutex> lock(s.mu);
    ++s.stats.num_allocs;
    auto it = s.free_lists.find(size);
    if (it != s.free_lists.end() && !it->second.empty()) {
      void* p = it->second.back();
      it->second.pop_back();
      s.stats.cached_bytes -= static_cast<int64_t>(size);
      s.stats.in_use_bytes += static_cast<int64_t>(size);
      note_peak(s.stats);
      return p;
    }
    ++s.stats.num_os_allocs;
    s.stats.in_use_bytes += static_cast<int64_t>(size);
    note_peak(s.stats);
  }
  return os_alloc(size);
}

void deallocate(void* p, size_t nbytes) {
  if (!p) return;
  const size_t size = allocation_size_class(nbytes);
  State& s = state();
  std::lock_guard<std::mutex> lock(s.mu);
  s.stats.in_use_bytes -= static_cast<int64_t>(size);
  if (!s.caching) {
    std::free(p);
    return;
  }
  s.free_lists[size].push_back(p);
  s.stats.cached_bytes += static_cast<int64_t>(size);
}

void empty_cache() {
  State& s = state();
  std::lock_guard<std::mutex> lock(s.mu);
  for (auto& [size, list] : s.free_lists)
    for (void* p : list) std::free(p);
  s.free_lists.clear();
  s.stats.cached_bytes = 0;
}

AllocatorStats allocator_stats() {
  State& s = state();
  std::lock_guard<std::mutex> lock(s.mu);
  return s.stats;
}

void reset_peak_stats() {
  State& s = state();
  std::lock_guard<std::mutex> lock(s.mu);
  s.stats.peak_in_use_bytes = s.stats.in_use_bytes;
  s.stats.peak_reserved_bytes = s.stats.in_use_bytes + s.stats.cached_bytes;
}

void set_caching_enabled(bool on) {
  if (!on) empty_cache();
  State& s = state();
  std::lock_guard<std::mutex> lock(s.mu);
  s.caching = on;
}

}  // namespace kg
