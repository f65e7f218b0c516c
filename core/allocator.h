// The caching allocator: the only place tensor memory comes from. 64-byte aligned, reuses freed blocks.
//
// Why: on this class of machine the first touch of a fresh 4 KiB page costs about 10 µs, which made PyTorch
// with the default allocator 3-4x slower than with a tuned one. Blocks freed by tensors go to per-size free
// lists and are handed out again without touching the OS; blocks of 2 MiB and more are 2 MiB aligned and
// advised as transparent huge pages, so even their first touch faults once per 2 MiB.
#pragma once

#include <cstddef>
#include <cstdint>

namespace kg {

struct AllocatorStats {
  int64_t in_use_bytes = 0;  // held by live tensors (rounded block sizes)
  int64_t cached_bytes = 0;  // freed blocks kept for reuse
  int64_t peak_in_use_bytes = 0;
  int64_t peak_reserved_bytes = 0;  // max of in_use + cached: what the process really held
  int64_t num_allocs = 0;           // calls to allocate
  int64_t num_os_allocs = 0;        // of those, how many went to the OS
};

/// Returns a 64-byte aligned block of at least nbytes (nbytes may be 0). Thread-safe. Throws kg::Error when
/// the OS refuses, naming the size.
void* allocate(size_t nbytes);
/// Returns a block from allocate(); nbytes must be the size it was allocated with.
void deallocate(void* p, size_t nbytes);
/// Frees every cached block back to the OS.
void empty_cache();
AllocatorStats allocator_stats();
/// Resets the peak counters to the current values (for benchmarks measuring one phase).
void reset_peak_stats();
/// The size class a request is rounded to (exposed for tests): at most 12.5% above nbytes, a multiple of 64.
size_t allocation_size_class(size_t nbytes);
/// Turns caching off (every free goes to the OS) or on; on by default. KG_NO_CACHING_ALLOCATOR=1 turns it
/// off.
void set_caching_enabled(bool on);

}  // namespace kg
