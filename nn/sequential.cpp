// Sequential and ModuleList.
#include "nn/sequential.h"

namespace kg::nn {

Tensor Sequential::forward(const Tensor& x) const {
  Tensor y = x;
  for (const auto& m : items_) y = m->forward(y);
  return y;
}

void Sequential::check_index(int64_t i) const {
  KG_CHECK(i >= 0 && i < size(), "Sequential::at: index ", i, " out of range [0, ", size(), ")");
}

void ModuleList::check_index(int64_t i) const {
  KG_CHECK(i >= 0 && i < size(), "ModuleList::at: index ", i, " out of range [0, ", size(), ")");
}

}  // namespace kg::nn
