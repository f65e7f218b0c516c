// Conv1d / Conv2d layers and the pointwise (1x1) convolution they share.
#include "nn/conv.h"

#include "core/ops.h"
#include "nn/init.h"

namespace kg::nn {

Tensor pointwise_conv(const Tensor& x, const Tensor& weight, const Tensor& bias) {
  KG_CHECK(x.dim() >= 2, "pointwise_conv: expected x (B, C, ...), got ", shape_str(x.shape()));
  const int64_t O = weight.size(0), C = weight.numel() / O;
  KG_CHECK(C == x.size(1), "pointwise_conv: weight ", shape_str(weight.shape()), " expects ", C,
           " input channels, x is ", shape_str(x.shape()));
  const int64_t B = x.size(0);
  Shape out_shape = x.shape();
  out_shape[1] = O;
  // One (O, C) x (C, L) GEMM per batch element, bias folded in.
  return conv1d_1x1(x.reshape({B, C, -1}), weight.reshape({O, C}), bias).view(out_shape);
}

Conv1d::Conv1d(const Options& o, Generator& gen) : opt_(o) {
  KG_CHECK(o.kernel == 1, "Conv1d: only kernel size 1 is supported, got ", o.kernel);
  KG_CHECK(o.in >= 1 && o.out >= 1, "Conv1d: in and out must be >= 1, got ", o.in, ", ", o.out);
  weight = register_parameter("weight", init::torch_default_weight({o.out, o.in, 1}, gen));
  if (o.bias) bias = register_parameter("bias", init::uniform_fan_in({o.out}, o.in, gen));
}

Tensor Conv1d::forward(const Tensor& x) const {
  KG_CHECK(x.dim() == 3 && x.size(1) == opt_.in, "Conv1d: expected x (B, ", opt_.in, ", N), got ",
           shape_str(x.shape()));
  return pointwise_conv(x, weight, bias);
}

Conv2d::Conv2d(const Options& o, Generator& gen) : opt_(o) {
  KG_CHECK(o.in >= 1 && o.out >= 1 && o.kernel >= 1 && o.stride >= 1 && o.padding >= 0 && o.dilation >= 1,
           "Conv2d: bad options (in ", o.in, ", out ", o.out, ", kernel ", o.kernel, ", stride ", o.stride,
           ", padding ", o.padding, ", dilation ", o.dilation, ")");
  weight = register_parameter("weight", init::torch_default_weight({o.out, o.in, o.kernel, o.kernel}, gen));
  if (o.bias)
    bias = register_parameter("bias", init::uniform_fan_in({o.out}, o.in * o.kernel * o.kernel, gen));
}

Tensor Conv2d::forward(const Tensor& x) const {
  KG_CHECK(x.dim() == 4 && x.size(1) == opt_.in, "Conv2d: expected x (B, ", opt_.in, ", H, W), got ",
           shape_str(x.shape()));
  if (opt_.kernel == 1 && opt_.stride == 1 && opt_.padding == 0) return pointwise_conv(x, weight, bias);
  return conv2d(x, weight, bias, conv2d_opts(opt_.stride, opt_.padding, opt_.dilation));
}

}  // namespace kg::nn
