// The scalar table's normalisation row kernels: f32 instantiations of the ref/norm.h templates.
#include "core/kernels/kernel_abi.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/norm.h"

namespace kg::kernels_detail {

void fill_norm_ref(KernelTable& t) {
  using namespace kg::ref;
  t.norm_stats = &norm_stats_ref<float>;
  t.norm_grad_stats = &norm_grad_stats_ref<float>;
  t.norm_affine = &norm_affine_ref<float>;
  t.norm_combine = &norm_combine_ref<float>;
}

}  // namespace kg::kernels_detail
