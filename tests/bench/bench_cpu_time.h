// Process CPU time (all threads) for the benchmarks: on a shared machine the wall-clock rate drops when other
// jobs take our cores, while flops per CPU-second (times the thread count) estimates the uncontended rate.
#pragma once

#include <ctime>

namespace kg::bench {

inline double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

}  // namespace kg::bench
