// The scalar kernel table: f32 instantiations of the ref/ templates.
#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/elementwise.h"

namespace kg::kernels_detail {

void fill_elementwise_ref(KernelTable& t) {
  using namespace kg::ref;
  t.add = &add_ref<float>;
  t.sub = &sub_ref<float>;
  t.mul = &mul_ref<float>;
  t.div = &div_ref<float>;
  t.maximum = &maximum_ref<float>;
  t.minimum = &minimum_ref<float>;
  t.add_scalar = &add_scalar_ref<float>;
  t.mul_scalar = &mul_scalar_ref<float>;
  t.axpy = &axpy_ref<float>;
  t.neg = &neg_ref<float>;
  t.exp = &exp_ref<float>;
  t.log = &log_ref<float>;
  t.sqrt = &sqrt_ref<float>;
  t.abs = &abs_ref<float>;
  t.relu = &relu_ref<float>;
  t.leaky_relu = &leaky_relu_ref<float>;
  t.softmax_rows = &softmax_rows_ref<float>;
  t.softmax_rows_backward = &softmax_rows_backward_ref<float>;
  t.leaky_relu_backward = &leaky_relu_backward_ref<float>;
  t.sigmoid = &sigmoid_ref<float>;
  t.tanh = &tanh_ref<float>;
  t.mish = &mish_ref<float>;
  t.relu_backward = &relu_backward_ref<float>;
  t.sigmoid_backward = &sigmoid_backward_ref<float>;
  t.tanh_backward = &tanh_backward_ref<float>;
  t.mish_backward = &mish_backward_ref<float>;
  t.sum = &sum_ref<float>;
  t.max = &max_ref<float>;
  t.min = &min_ref<float>;
}

void fill_select_ref(KernelTable& t) { t.topk_scan = &ref::topk_scan_ref<float>; }

}  // namespace kg::kernels_detail
