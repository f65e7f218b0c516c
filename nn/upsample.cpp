// Upsample layer.
#include "nn/upsample.h"

#include "core/ops.h"

namespace kg::nn {

Upsample::Upsample(const Options& o) : opt_(o) {
  KG_CHECK(o.scale >= 1, "Upsample: scale must be >= 1, got ", o.scale);
}

Tensor Upsample::forward(const Tensor& x) const {
  KG_CHECK(x.dim() == 4, "Upsample: expected x (B, C, H, W), got ", shape_str(x.shape()));
  const int64_t oh = x.size(2) * opt_.scale, ow = x.size(3) * opt_.scale;
  if (opt_.mode == Mode::nearest) return upsample_nearest2d(x, oh, ow);
  return upsample_bilinear2d(x, oh, ow, opt_.align_corners);
}

}  // namespace kg::nn
