// matmul / bmm / linear and the batched GEMM helper they (and the pointwise conv) share; cross (a composite).
#include "core/ops/linalg.h"

#include <algorithm>
#include <cstring>

#include "core/autograd/node.h"
#include "core/kernels/kernels.h"
#include "core/kernels/ref/gemm.h"
#include "core/ops.h"
#include "core/ops/dispatch.h"
#include "core/parallel.h"

namespace kg {
namespace detail {

bool gemm_operand(int64_t rows, int64_t cols, int64_t rs, int64_t cs, GemmOperand* out) {
  // A dim of size 1 may carry any stride; pick the layout whose leading dim is valid for the GEMM.
  if ((cs == 1 || cols == 1) && (rows == 1 || rs >= cols)) {
    *out = {false, rows == 1 ? std::max<int64_t>(cols, 1) : rs};
    return true;
  }
  if ((rs == 1 || rows == 1) && (cols == 1 || cs >= rows)) {
    *out = {true, cols == 1 ? std::max<int64_t>(rows, 1) : cs};
    return true;
  }
  return false;
}

namespace {

template <class T>
void gemm1(bool ta, bool tb, int64_t M, int64_t N, int64_t K, T alpha, const T* A, int64_t lda, const T* B,
           int64_t ldb, T beta, T* C, int64_t ldc) {
  if (M == 0 || N == 0) return;
  if (K == 0) {  // C = beta * C (beta 0 overwrites)
    for (int64_t i = 0; i < M; ++i)
      for (int64_t j = 0; j < N; ++j) C[i * ldc + j] = beta == T(0) ? T(0) : beta * C[i * ldc + j];
    return;
  }
  if constexpr (std::is_same_v<T, float>) {
    kernels().sgemm(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
  } else {
    ref::gemm_ref<T>(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
  }
}

bool uniform_steps(int64_t nb, const int64_t* off, int64_t step) {
  for (int64_t i = 1; i < nb; ++i)
    if (off[i] != off[0] + i * step) return false;
  return true;
}

}  // namespace

template <class T>
void batched_gemm(int64_t nb, int64_t M, int64_t N, int64_t K, T alpha, const T* A, GemmOperand oa,
                  const int64_t* off_a, const T* B, GemmOperand ob, const int64_t* off_b, T beta, T* C,
                  int64_t ldc, const int64_t* off_c) {
  if (nb <= 0) return;
  auto one = [&](int64_t i, T bt) {
    gemm1<T>(oa.trans, ob.trans, M, N, K, alpha, A + off_a[i], oa.ld, B + off_b[i], ob.ld, bt, C + off_c[i],
             ldc);
  };
  if (nb == 1) return one(0, beta);
  const bool same_c = uniform_steps(nb, off_c, 0);
  if (!same_c) {
    // Rows of op(A) stacked in memory and a shared B: one tall GEMM.
    if (!oa.trans && uniform_steps(nb, off_b, 0) && uniform_steps(nb, off_a, M * oa.ld) &&
        uniform_steps(nb, off_c, M * ldc)) {
      gemm1<T>(false, ob.trans, M * nb, N, K, alpha, A + off_a[0], oa.ld, B + off_b[0], ob.ld, beta,
               C + off_c[0], ldc);
      return;
    }
    // Many small products: one per thread (sgemm runs serially inside a parallel region). Large ones use the
    // threaded GEMM one after the other. The double reference GEMM is single-threaded: always split.
    const double work = static_cast<double>(M) * N * K;
    if (!std::is_same_v<T, float> || work < (1 << 21)) {
      const int64_t grain = std::max<int64_t>(1, static_cast<int64_t>((1 << 18) / std::max(work, 1.0)));
      parallel_for(0, nb, grain, [&](int64_t b, int64_t e) {
        for (int64_t i = b; i < e; ++i) one(i, beta);
      });
    } else {
      for (int64_t i = 0; i < nb; ++i) one(i, beta);
    }
    return;
  }
  // Every product lands in the same C: a sum over the batch. When the depth dim of both operands is stacked
  // in memory, the sum is one GEMM with depth nb * K.
  if (oa.trans && !ob.trans && uniform_steps(nb, off_a, K * oa.ld) && uniform_steps(nb, off_b, K * ob.ld)) {
    gemm1<T>(true, false, M, N, K * nb, alpha, A + off_a[0], oa.ld, B + off_b[0], ob.ld, beta, C + off_c[0],
             ldc);
    return;
  }
  one(0, beta);
  for (int64_t i = 1; i < nb; ++i) one(i, T(1));
}

template void batched_gemm<float>(int64_t, int64_t, int64_t, int64_t, float, const float*, GemmOperand,
                                  const int64_t*, const float*, GemmOperand, const int64_t*, float, float*,
                                  int64_t, const int64_t*);
template void batched_gemm<double>(int64_t, int64_t, int64_t, int64_t, double, const double*, GemmOperand,
                                   const int64_t*, const double*, GemmOperand, const int64_t*, double,
                                   double*, int64_t, const int64_t*);

}  // namespace detail

namespace {

using detail::GemmOperand;

/// Element offsets of x's matrices for every index of the broadcast batch shape `bs` (x: (..., R, C)).
std::vector<int64_t> batch_offsets(const Tensor& x, const Shape& bs) {
  const int64_t nbd = x.dim() - 2;
  const int64_t lead = static_cast<int64_t>(bs.size()) - nbd;
  const int64_t nb = numel_of(bs);
  std::vector<int64_t> off(static_cast<size_t>(nb), 0);
  std::vector<int64_t> idx(bs.size(), 0);
  for (int64_t i = 0; i < nb; ++i) {
    int64_t o = 0;
    for (int64_t d = lead; d < static_cast<int64_t>(bs.size()); ++d) {
      const int64_t xd = d - lead;
      if (x.size(xd) != 1) o += idx[static_cast<size_t>(d)] * x.stride(xd);
    }
    off[static_cast<size_t>(i)] = o;
    for (size_t d = bs.size(); d-- > 0;) {
      if (++idx[d] < bs[d]) break;
      idx[d] = 0;
    }
  }
  return off;
}

std::vector<int64_t> stacked_offsets(int64_t nb, int64_t step) {
  std::vector<int64_t> off(static_cast<size_t>(nb));
  for (int64_t i = 0; i < nb; ++i) off[static_cast<size_t>(i)] = i * step;
  return off;
}

/// A detached operand usable by the GEMM: x itself when its last two dims have a GEMM layout, else a copy.
Tensor gemm_ready(const Tensor& x, GemmOperand* op) {
  Tensor d = x.detach();
  if (detail::gemm_operand(d.size(-2), d.size(-1), d.stride(-2), d.stride(-1), op)) return d;
  d = d.contiguous();
  detail::gemm_operand(d.size(-2), d.size(-1), d.stride(-2), d.stride(-1), op);
  return d;
}

Shape batch_shape(const Tensor& x) { return Shape(x.shape().begin(), x.shape().end() - 2); }

GemmOperand flipped(GemmOperand o) { return {!o.trans, o.ld}; }

struct MatmulBackward final : autograd::Node {
  Tensor a, b;  // detached, GEMM-ready layouts
  GemmOperand oa, ob;
  Shape bs;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const Tensor g = g_in.contiguous();
    const int64_t M = a.size(-2), K = a.size(-1), N = b.size(-1), nb = numel_of(bs);
    const std::vector<int64_t> off_g = stacked_offsets(nb, M * N);
    const std::vector<int64_t> off_a = batch_offsets(a, bs), off_b = batch_offsets(b, bs);
    const GemmOperand og{false, N};
    std::vector<Tensor> out(2);
    detail::visit_float(g.dtype(), "matmul backward", [&]<class T>() {
      if (needs_grad(0)) {  // gA_i = g_i * op(B_i)^T  (M, K)
        const bool single = numel_of(batch_shape(a)) == 1;
        Shape s = single ? a.shape() : bs;
        if (!single) {
          s.push_back(M);
          s.push_back(K);
        }
        Tensor ga = nb == 0 ? zeros(s, g.dtype()) : empty(s, g.dtype());  // an empty batch sums to 0
        const std::vector<int64_t> off_c = single ? std::vector<int64_t>(nb, 0) : stacked_offsets(nb, M * K);
        detail::batched_gemm<T>(nb, M, K, N, T(1), g.data<T>(), og, off_g.data(), b.data<T>(), flipped(ob),
                                off_b.data(), T(0), ga.data<T>(), K, off_c.data());
        out[0] = ga;
      }
      if (needs_grad(1)) {  // gB_i = op(A_i)^T * g_i  (K, N)
        const bool single = numel_of(batch_shape(b)) == 1;
        Shape s = single ? b.shape() : bs;
        if (!single) {
          s.push_back(K);
          s.push_back(N);
        }
        Tensor gb = nb == 0 ? zeros(s, g.dtype()) : empty(s, g.dtype());
        const std::vector<int64_t> off_c = single ? std::vector<int64_t>(nb, 0) : stacked_offsets(nb, K * N);
        detail::batched_gemm<T>(nb, K, N, M, T(1), a.data<T>(), flipped(oa), off_a.data(), g.data<T>(), og,
                                off_g.data(), T(0), gb.data<T>(), N, off_c.data());
        out[1] = gb;
      }
    });
    return out;
  }
  void release_saved() override { a = b = Tensor(); }
  const char* name() const override { return "MatmulBackward"; }
};

void check_float_pair(const Tensor& a, const Tensor& b, const char* op) {
  KG_CHECK(a.dtype() == b.dtype(), op, ": dtypes differ (", dtype_name(a.dtype()), " vs ",
           dtype_name(b.dtype()), ")");
  KG_CHECK(a.dtype() == DType::f32 || a.dtype() == DType::f64, op, ": expected f32 or f64 tensors, got ",
           dtype_name(a.dtype()));
}

/// a: (..., M, K), b: (..., K, N), both at least 2-D.
Tensor matmul_nd(const Tensor& a, const Tensor& b, const char* op) {
  const int64_t M = a.size(-2), K = a.size(-1), N = b.size(-1);
  KG_CHECK(b.size(-2) == K, op, ": inner sizes differ: a ", shape_str(a.shape()), " and b ",
           shape_str(b.shape()), " (expected a (..., M, K) and b (..., K, N))");
  Shape bs;
  {
    const Shape ba = batch_shape(a), bb = batch_shape(b);
    const size_t n = std::max(ba.size(), bb.size());
    bs.assign(n, 1);
    for (size_t i = 0; i < n; ++i) {
      const int64_t x = i < n - ba.size() ? 1 : ba[i - (n - ba.size())];
      const int64_t y = i < n - bb.size() ? 1 : bb[i - (n - bb.size())];
      KG_CHECK(x == y || x == 1 || y == 1, op, ": batch dims of a ", shape_str(a.shape()), " and b ",
               shape_str(b.shape()), " do not broadcast");
      bs[i] = x == 1 ? y : x;
    }
  }
  GemmOperand oa, ob;
  const Tensor ad = gemm_ready(a, &oa), bd = gemm_ready(b, &ob);
  Shape os = bs;
  os.push_back(M);
  os.push_back(N);
  Tensor out = empty(os, a.dtype());
  const int64_t nb = numel_of(bs);
  const std::vector<int64_t> off_a = batch_offsets(ad, bs), off_b = batch_offsets(bd, bs),
                             off_c = stacked_offsets(nb, M * N);
  detail::visit_float(a.dtype(), op, [&]<class T>() {
    detail::batched_gemm<T>(nb, M, N, K, T(1), ad.data<T>(), oa, off_a.data(), bd.data<T>(), ob, off_b.data(),
                            T(0), out.data<T>(), N, off_c.data());
  });
  autograd::record<MatmulBackward>(out, {a, b}, [&](MatmulBackward& n) {
    n.a = ad;
    n.b = bd;
    n.oa = oa;
    n.ob = ob;
    n.bs = bs;
  });
  return out;
}

}  // namespace

Tensor matmul(const Tensor& a, const Tensor& b) {
  check_float_pair(a, b, "matmul");
  KG_CHECK(a.dim() >= 1 && b.dim() >= 1, "matmul: 0-d operand (a ", shape_str(a.shape()), ", b ",
           shape_str(b.shape()), ")");
  const Tensor a2 = a.dim() == 1 ? a.unsqueeze(0) : a;
  const Tensor b2 = b.dim() == 1 ? b.unsqueeze(1) : b;
  Tensor r = matmul_nd(a2, b2, "matmul");
  if (b.dim() == 1) r = r.squeeze(-1);
  if (a.dim() == 1) r = r.squeeze(r.dim() - (b.dim() == 1 ? 1 : 2));
  return r;
}

Tensor bmm(const Tensor& a, const Tensor& b) {
  check_float_pair(a, b, "bmm");
  KG_CHECK(a.dim() == 3 && b.dim() == 3 && a.size(0) == b.size(0),
           "bmm: expected a (B, M, K) and b (B, K, N), got ", shape_str(a.shape()), " and ",
           shape_str(b.shape()));
  return matmul_nd(a, b, "bmm");
}

// ---- linear ----

namespace {

struct LinearBackward final : autograd::Node {
  Tensor x, w;  // x: (rows, in) GEMM-ready; w: (out, in) GEMM-ready
  GemmOperand ox, ow;
  Shape x_shape;
  std::vector<Tensor> apply(const Tensor& g_in) override {
    const int64_t rows = x.size(0), in = x.size(1), outf = w.size(0);
    const Tensor g = g_in.reshape({rows, outf}).contiguous();
    const int64_t zero = 0;
    std::vector<Tensor> out(3);
    detail::visit_float(g.dtype(), "linear backward", [&]<class T>() {
      if (needs_grad(0)) {  // gx = g (rows, out) * W (out, in)
        Tensor gx = empty({rows, in}, g.dtype());
        detail::batched_gemm<T>(1, rows, in, outf, T(1), g.data<T>(), {false, outf}, &zero, w.data<T>(), ow,
                                &zero, T(0), gx.data<T>(), in, &zero);
        out[0] = gx.view(x_shape);
      }
      if (needs_grad(1)) {  // gW = g^T (out, rows) * x (rows, in)
        Tensor gw = empty({outf, in}, g.dtype());
        detail::batched_gemm<T>(1, outf, in, rows, T(1), g.data<T>(), {true, outf}, &zero, x.data<T>(), ox,
                                &zero, T(0), gw.data<T>(), in, &zero);
        out[1] = gw;
      }
    });
    if (needs_grad(2)) out[2] = sum(g, {0});
    return out;
  }
  void release_saved() override { x = w = Tensor(); }
  const char* name() const override { return "LinearBackward"; }
};

}  // namespace

Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias) {
  check_float_pair(x, weight, "linear");
  KG_CHECK(weight.dim() == 2, "linear: weight must be (out, in), got ", shape_str(weight.shape()));
  const int64_t in = weight.size(1), outf = weight.size(0);
  KG_CHECK(x.dim() >= 1 && x.size(-1) == in, "linear: x ", shape_str(x.shape()),
           " does not end in in_features ", in, " of weight ", shape_str(weight.shape()));
  if (bias.defined()) {
    KG_CHECK(bias.dtype() == x.dtype(), "linear: bias dtype ", dtype_name(bias.dtype()), " differs from x's ",
             dtype_name(x.dtype()));
    KG_CHECK(bias.dim() == 1 && bias.size(0) == outf, "linear: bias must be (", outf, "), got ",
             shape_str(bias.shape()));
  }
  int64_t rows = 1;
  for (int64_t d = 0; d + 1 < x.dim(); ++d) rows *= x.size(d);
  GemmOperand ox, ow;
  Tensor xd = gemm_ready(x.detach().reshape({rows, in}), &ox);
  Tensor wd = gemm_ready(weight, &ow);
  Tensor y = empty({rows, outf}, x.dtype());
  const int64_t zero = 0;
  detail::visit_float(x.dtype(), "linear", [&]<class T>() {
    T beta = T(0);
    if (bias.defined()) {  // prefill the rows with the bias and let the GEMM add onto it
      const Tensor bc = bias.detach().contiguous();
      const T* pb = bc.data<T>();
      T* py = y.data<T>();
      parallel_for(0, rows, std::max<int64_t>(1, 8192 / std::max<int64_t>(outf, 1)),
                   [&](int64_t b, int64_t e) {
                     for (int64_t r = b; r < e; ++r)
                       std::memcpy(py + r * outf, pb, sizeof(T) * static_cast<size_t>(outf));
                   });
      beta = T(1);
    }
    detail::batched_gemm<T>(1, rows, outf, in, T(1), xd.data<T>(), ox, &zero, wd.data<T>(), flipped(ow),
                            &zero, beta, y.data<T>(), outf, &zero);
  });
  Shape os(x.shape().begin(), x.shape().end() - 1);
  os.push_back(outf);
  y = y.view(os);
  autograd::record<LinearBackward>(y, {x, weight, bias}, [&](LinearBackward& n) {
    n.x = xd;
    n.w = wd;
    n.ox = ox;
    n.ow = ow;
    n.x_shape = x.shape();
  });
  return y;
}

// ---- cross ----

Tensor cross(const Tensor& a, const Tensor& b, int64_t dim_in) {
  KG_CHECK(a.dtype() == b.dtype(), "cross: dtypes differ (", dtype_name(a.dtype()), " vs ",
           dtype_name(b.dtype()), ")");
  detail::visit_float(a.dtype(), "cross", []<class T>() {});
  const Shape shape = broadcast_shapes(a.shape(), b.shape());
  KG_CHECK(!shape.empty(), "cross: inputs must have at least one dim");
  const int64_t dim = normalize_dim(dim_in, static_cast<int64_t>(shape.size()), "cross");
  KG_CHECK(shape[static_cast<size_t>(dim)] == 3, "cross: dim ", dim, " must have size 3, got a of shape ",
           shape_str(a.shape()), " and b of shape ", shape_str(b.shape()));
  const Tensor ae = a.expand(shape), be = b.expand(shape);
  auto c = [&](const Tensor& t, int64_t i) { return t.narrow(dim, i, 1); };
  return cat({sub(mul(c(ae, 1), c(be, 2)), mul(c(ae, 2), c(be, 1))),
              sub(mul(c(ae, 2), c(be, 0)), mul(c(ae, 0), c(be, 2))),
              sub(mul(c(ae, 0), c(be, 1)), mul(c(ae, 1), c(be, 0)))},
             dim);
}

}  // namespace kg
