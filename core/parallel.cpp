// parallel_for on OpenMP: one static chunk per thread, serial fallback for small ranges and nesting.
#include "core/parallel.h"

#include <omp.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <mutex>

#include "core/check.h"
#include "core/thread_limit.h"

namespace kg {
namespace {
thread_local bool tl_in_parallel = false;
}

void check_thread_count(int64_t n, const std::string& what) {
  KG_CHECK(n >= 0 && n <= kMaxThreads, what, " = ", n, ": expected 0..", kMaxThreads,
           " threads (0: the default)");
}

// OMP_NUM_THREADS (or omp_set_num_threads elsewhere) beyond kMaxThreads is clamped, with one warning.
int num_threads() {
  const int n = omp_get_max_threads();
  if (n <= kMaxThreads) return n;
  static std::once_flag warned;
  std::call_once(warned, [n] {
    std::fprintf(stderr,
                 "kgpose: warning: %d compute threads requested (OMP_NUM_THREADS?); using at most %d\n", n,
                 kMaxThreads);
  });
  return kMaxThreads;
}

void set_num_threads(int n) {
  KG_CHECK(n >= 1 && n <= kMaxThreads, "set_num_threads: expected n in 1..", kMaxThreads, ", got ", n);
  omp_set_num_threads(n);
}

bool in_parallel_region() { return tl_in_parallel || omp_in_parallel(); }

void parallel_for(int64_t begin, int64_t end, int64_t grain,
                  const std::function<void(int64_t, int64_t)>& fn) {
  if (end <= begin) return;
  const int64_t n = end - begin;
  grain = std::max<int64_t>(grain, 1);
  const int64_t max_chunks = (n + grain - 1) / grain;
  const int threads = static_cast<int>(std::min<int64_t>(num_threads(), max_chunks));
  if (threads <= 1 || in_parallel_region()) {
    fn(begin, end);
    return;
  }
  std::exception_ptr error;
  std::mutex error_mutex;
#pragma omp parallel num_threads(threads)
  {
    tl_in_parallel = true;
    const int t = omp_get_thread_num();
    const int nt = omp_get_num_threads();
    const int64_t chunk = (n + nt - 1) / nt;
    const int64_t b = begin + t * chunk;
    const int64_t e = std::min(end, b + chunk);
    if (b < e) {
      try {
        fn(b, e);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
      }
    }
    tl_in_parallel = false;
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace kg
