// Storage: a refcounted block of tensor memory from the caching allocator (or borrowed from the caller).
#pragma once

#include <cstddef>
#include <functional>
#include <memory>

namespace kg {

class Storage {
 public:
  /// A new block of nbytes from the caching allocator (uninitialised).
  explicit Storage(size_t nbytes);
  /// Borrowed memory: `deleter` (may be empty) runs when the last tensor using it goes away.
  Storage(void* data, size_t nbytes, std::function<void(void*)> deleter);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;

  void* data() const { return data_; }
  size_t nbytes() const { return nbytes_; }

 private:
  void* data_ = nullptr;
  size_t nbytes_ = 0;
  bool owned_ = true;
  std::function<void(void*)> deleter_;
};

}  // namespace kg
