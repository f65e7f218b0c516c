// Storage: owns allocator blocks, or wraps borrowed memory.
#include "core/storage.h"

#include "core/allocator.h"

namespace kg {

Storage::Storage(size_t nbytes) : data_(allocate(nbytes)), nbytes_(nbytes), owned_(true) {}

Storage::Storage(void* data, size_t nbytes, std::function<void(void*)> deleter)
    : data_(data), nbytes_(nbytes), owned_(false), deleter_(std::move(deleter)) {}

Storage::~Storage() {
  if (owned_) {
    deallocate(data_, nbytes_);
  } else if (deleter_) {
    deleter_(data_);
  }
}

}  // namespace kg
