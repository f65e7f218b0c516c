// Threads for compute: parallel_for over an index range (OpenMP underneath). The only place with `#pragma
// omp`.
#pragma once

#include <cstdint>
#include <functional>

namespace kg {

/// Number of compute threads (default: OMP_NUM_THREADS, else the number of cores).
int num_threads();
/// Sets the number of compute threads for all later parallel_for calls (n >= 1).
void set_num_threads(int n);
/// True inside a parallel_for body; nested calls then run serially (no nested parallel regions).
bool in_parallel_region();

/// Calls fn(b, e) on disjoint chunks [b, e) covering [begin, end), each at least `grain` long (except the
/// last), in parallel when the range is worth splitting. fn must not throw across threads: an exception
/// thrown in a chunk is captured and rethrown on the calling thread after all chunks finish.
void parallel_for(int64_t begin, int64_t end, int64_t grain, const std::function<void(int64_t, int64_t)>& fn);

/// parallel_for with a grain chosen for elementwise work over n floats (about 32 KiB a chunk).
inline void run_elementwise(int64_t n, const std::function<void(int64_t, int64_t)>& fn) {
  parallel_for(0, n, 8192, fn);
}

}  // namespace kg
