// Pooling layers.
#include "nn/pool.h"

#include "core/ops.h"

namespace kg::nn {

Tensor MaxPool2d::forward(const Tensor& x) const { return max_pool2d(x, pool2d(kernel_, stride_, padding_)); }
Tensor AdaptiveAvgPool2d::forward(const Tensor& x) const { return adaptive_avg_pool2d(x, out_h_, out_w_); }

}  // namespace kg::nn
