// The bound on every thread count a user can ask for (compute threads, loader workers), apart from
// core/parallel.h so that the programs and the config can check a request without pulling in OpenMP.
#pragma once

#include <cstdint>
#include <string>

namespace kg {

/// The most compute threads parallel_for uses, and the most any thread-count option accepts. OpenMP runtimes
/// crash (GOMP: a stack overflow inside GOMP_parallel) on counts far beyond it; no machine kgpose runs on
/// has more cores.
inline constexpr int kMaxThreads = 1024;

/// Throws kg::Error "<what> = <n>: expected 0..kMaxThreads (0: the default)" unless 0 <= n <= kMaxThreads.
/// `what` names the option or key (e.g. "--threads", "train.num_threads").
void check_thread_count(int64_t n, const std::string& what);

}  // namespace kg
