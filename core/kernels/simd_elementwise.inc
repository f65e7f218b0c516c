// SIMD elementwise kernels and reductions written once over a tiny vector vocabulary, textually included by
// avx2/elementwise_avx2.cpp and avx512/elementwise_avx512.cpp INSIDE their anonymous namespaces (so every
// function here has internal linkage and is compiled only with that file's ISA flags: no ODR/SIGILL risk).
//
// The including file defines: vf (float vector), vm (lane mask), kW (lanes), and the primitives
//   vset1 vloadu vstoreu vload_n vstore_n vadd vsub vmul vdiv vfmadd(a,b,c)=a*b+c vmax_raw(a,b)=(a>b?a:b)
//   vmin_raw(a,b)=(a<b?a:b) vsqrt vabs vneg vround vcmp_lt vcmp_gt vcmp_unord vselect(m,a,b)=(m?a:b) vm_or vany
//   vscale2(p, k) = p * 2^k rounded once (integral k in [-252, 252], p in [0.5, 2]), vfrexp(x, &m) -> exponent e
//   with x = m * 2^e, m in [0.5, 1) (x normal, positive), vtail_mask(n) (first n lanes), vreduce_add vreduce_max
//   vreduce_min.
// Approximations (Cephes-style polynomials; max relative errors vs the ref measured in
// tests/core/kernels/test_elementwise.cpp): exp, log, tanh, sigmoid, mish and mish_backward.

template <class F>
void map_unary(float* y, const float* x, int64_t n, F f) {
  int64_t i = 0;
  for (; i + kW <= n; i += kW) vstoreu(y + i, f(vloadu(x + i)));
  if (i < n) vstore_n(y + i, f(vload_n(x + i, n - i)), n - i);
}
template <class F>
void map_binary(float* y, const float* a, const float* b, int64_t n, F f) {
  int64_t i = 0;
  for (; i + kW <= n; i += kW) vstoreu(y + i, f(vloadu(a + i), vloadu(b + i)));
  if (i < n) vstore_n(y + i, f(vload_n(a + i, n - i), vload_n(b + i, n - i)), n - i);
}

// exp: x = k ln2 + r, |r| <= ln2/2, exp(r) by a degree-7 Taylor-like polynomial (Cephes expf), times 2^k by
// vscale2 (one rounding, so results down to the denormal range come out right). The clamp keeps NaN (its
// operand order) and is wide enough that no select is needed: x >= 88.7229 overflows to inf, x <= -103.98
// rounds to 0, as exp does.
inline vf vexp(vf x) {
  const vf xc = vmin_raw(vset1(89.f), vmax_raw(vset1(-110.f), x));
  const vf k = vround(vmul(xc, vset1(1.44269504088896341f)));
  vf r = vfmadd(k, vset1(-0.693359375f), xc);
  r = vfmadd(k, vset1(2.12194440e-4f), r);
  vf p = vset1(1.9875691500E-4f);
  p = vfmadd(p, r, vset1(1.3981999507E-3f));
  p = vfmadd(p, r, vset1(8.3334519073E-3f));
  p = vfmadd(p, r, vset1(4.1665795894E-2f));
  p = vfmadd(p, r, vset1(1.6666665459E-1f));
  p = vfmadd(p, r, vset1(5.0000001201E-1f));
  p = vfmadd(p, vmul(r, r), vadd(r, vset1(1.f)));
  return vscale2(p, k);
}

// log: x = m 2^e with m in [sqrt(1/2), sqrt(2)), log(1+f) by Cephes logf's polynomial. Denormals are scaled
// by 2^23 first. x < 0 -> NaN, 0 -> -inf, inf -> inf, NaN -> NaN.
inline vf vlog(vf x) {
  const vf tiny = vset1(1.17549435e-38f);
  const vm denorm = vcmp_lt(x, tiny);
  const vf xs = vselect(denorm, vmul(x, vset1(8388608.f)), x);
  vf m;
  vf e = vfrexp(xs, &m);
  e = vselect(denorm, vsub(e, vset1(23.f)), e);
  const vm small = vcmp_lt(m, vset1(0.707106781186547524f));
  e = vselect(small, vsub(e, vset1(1.f)), e);
  const vf f = vsub(vselect(small, vadd(m, m), m), vset1(1.f));
  const vf z = vmul(f, f);
  vf p = vset1(7.0376836292E-2f);
  p = vfmadd(p, f, vset1(-1.1514610310E-1f));
  p = vfmadd(p, f, vset1(1.1676998740E-1f));
  p = vfmadd(p, f, vset1(-1.2420140846E-1f));
  p = vfmadd(p, f, vset1(1.4249322787E-1f));
  p = vfmadd(p, f, vset1(-1.6668057665E-1f));
  p = vfmadd(p, f, vset1(2.0000714765E-1f));
  p = vfmadd(p, f, vset1(-2.4999993993E-1f));
  p = vfmadd(p, f, vset1(3.3333331174E-1f));
  vf y = vmul(vmul(p, f), z);
  y = vfmadd(e, vset1(-2.12194440e-4f), y);
  y = vfmadd(z, vset1(-0.5f), y);
  vf res = vadd(f, y);
  res = vfmadd(e, vset1(0.693359375f), res);
  const vf zero = vset1(0.f);
  res = vselect(vcmp_lt(x, zero), vset1(__builtin_nanf("")), res);
  res = vselect(vcmp_lt(vabs(x), vset1(1e-45f)), vset1(-__builtin_inff()), res);  // +-0 (denormals are >= 1.4e-45)
  res = vselect(vcmp_gt(x, vset1(3.40282347e38f)), x, res);                        // +inf
  return vselect(vcmp_unord(x, x), x, res);
}

// tanh: odd polynomial for |x| < 0.625 (Cephes tanhf), else 1 - 2 / (exp(2|x|) + 1) with the sign of x.
inline vf vtanh(vf x) {
  const vf ax = vabs(x);
  const vf z = vmul(x, x);
  vf p = vset1(-5.70498872745E-3f);
  p = vfmadd(p, z, vset1(2.06390887954E-2f));
  p = vfmadd(p, z, vset1(-5.37397155531E-2f));
  p = vfmadd(p, z, vset1(1.33314422036E-1f));
  p = vfmadd(p, z, vset1(-3.33332819422E-1f));
  const vf small = vfmadd(vmul(p, z), x, x);
  const vf e = vexp(vadd(ax, ax));
  vf big = vsub(vset1(1.f), vdiv(vset1(2.f), vadd(e, vset1(1.f))));
  big = vselect(vcmp_lt(x, vset1(0.f)), vneg(big), big);
  return vselect(vcmp_lt(ax, vset1(0.625f)), small, big);
}

// sigmoid from exp(-|x|) so neither side overflows.
inline vf vsigmoid(vf x) {
  const vf e = vexp(vneg(vabs(x)));
  const vf inv = vdiv(vset1(1.f), vadd(vset1(1.f), e));
  return vselect(vcmp_lt(x, vset1(0.f)), vmul(e, inv), inv);
}

// mish(x) = x tanh(log(1 + e^x)) = x w / (w + 2) with w = n (n + 2), n = e^x: no cancellation anywhere.
// For x > 20, w / (w + 2) rounds to 1 in float, so n = e^min(x, 20) gives x itself there (and keeps NaN and inf).
inline vf vmish(vf x) {
  const vf n = vexp(vmin_raw(x, vset1(20.f)));
  const vf w = vmul(n, vadd(n, vset1(2.f)));
  return vmul(x, vdiv(w, vadd(w, vset1(2.f))));
}
// mish'(x) = t + x sigmoid(x) (1 - t^2), t = w / (w + 2), 1 - t^2 = 4 (w + 1) / (w + 2)^2.
inline vf vmish_grad(vf x) {
  const vf n = vexp(vmin_raw(x, vset1(20.f)));
  const vf w = vmul(n, vadd(n, vset1(2.f)));
  const vf d = vadd(w, vset1(2.f));
  const vf t = vdiv(w, d);
  const vf sech2 = vdiv(vmul(vset1(4.f), vadd(w, vset1(1.f))), vmul(d, d));
  const vf sig = vdiv(n, vadd(n, vset1(1.f)));
  const vf g = vfmadd(vmul(x, sig), sech2, t);
  return vselect(vcmp_gt(x, vset1(20.f)), vset1(1.f), g);
}

// NaN-propagating max/min matching ref::max_scalar_ref/min_scalar_ref.
inline vf vmaximum(vf a, vf b) { return vselect(vcmp_unord(b, b), b, vmax_raw(b, a)); }
inline vf vminimum(vf a, vf b) { return vselect(vcmp_unord(b, b), b, vmin_raw(b, a)); }

void k_add(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vadd(u, v); }); }
void k_sub(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vsub(u, v); }); }
void k_mul(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vmul(u, v); }); }
void k_div(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vdiv(u, v); }); }
void k_maximum(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vmaximum(u, v); }); }
void k_minimum(float* y, const float* a, const float* b, int64_t n) { map_binary(y, a, b, n, [](vf u, vf v) { return vminimum(u, v); }); }
void k_add_scalar(float* y, const float* a, float s, int64_t n) {
  const vf sv = vset1(s);
  map_unary(y, a, n, [sv](vf u) { return vadd(u, sv); });
}
void k_mul_scalar(float* y, const float* a, float s, int64_t n) {
  const vf sv = vset1(s);
  map_unary(y, a, n, [sv](vf u) { return vmul(u, sv); });
}
void k_axpy(float* y, const float* a, float s, int64_t n) {
  const vf sv = vset1(s);
  map_binary(y, a, y, n, [sv](vf u, vf v) { return vfmadd(sv, u, v); });
}
void k_neg(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vneg(u); }); }
void k_exp(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vexp(u); }); }
void k_log(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vlog(u); }); }
void k_sqrt(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vsqrt(u); }); }
void k_abs(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vabs(u); }); }
void k_relu(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vmax_raw(vset1(0.f), u); }); }
void k_sigmoid(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vsigmoid(u); }); }
void k_tanh(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vtanh(u); }); }
void k_mish(float* y, const float* x, int64_t n) { map_unary(y, x, n, [](vf u) { return vmish(u); }); }
void k_leaky_relu(float* y, const float* x, float s, int64_t n) {
  const vf sv = vset1(s);
  map_unary(y, x, n, [sv](vf u) { return vselect(vcmp_gt(u, vset1(0.f)), u, vmul(sv, u)); });
}
void k_leaky_relu_backward(float* gx, const float* x, const float* gy, float s, int64_t n) {
  const vf sv = vset1(s);
  map_binary(gx, x, gy, n, [sv](vf u, vf g) { return vselect(vcmp_gt(u, vset1(0.f)), g, vmul(sv, g)); });
}
void k_relu_backward(float* gx, const float* y, const float* gy, int64_t n) {
  map_binary(gx, y, gy, n, [](vf s, vf g) { return vselect(vcmp_gt(s, vset1(0.f)), g, vset1(0.f)); });
}
void k_sigmoid_backward(float* gx, const float* y, const float* gy, int64_t n) {
  map_binary(gx, y, gy, n, [](vf s, vf g) { return vmul(g, vmul(s, vsub(vset1(1.f), s))); });
}
void k_tanh_backward(float* gx, const float* y, const float* gy, int64_t n) {
  map_binary(gx, y, gy, n, [](vf s, vf g) { return vmul(g, vsub(vset1(1.f), vmul(s, s))); });
}
void k_mish_backward(float* gx, const float* x, const float* gy, int64_t n) {
  map_binary(gx, x, gy, n, [](vf s, vf g) { return vmul(g, vmish_grad(s)); });
}

// Sum: 4 vector accumulators within blocks of kSumBlock elements, block totals added into a running vector.
constexpr int64_t kSumBlock = 1024;
float k_sum(const float* x, int64_t n) {
  vf total = vset1(0.f);
  for (int64_t b = 0; b < n; b += kSumBlock) {
    const int64_t e = b + kSumBlock < n ? b + kSumBlock : n;
    vf s0 = vset1(0.f), s1 = s0, s2 = s0, s3 = s0;
    int64_t i = b;
    for (; i + 4 * kW <= e; i += 4 * kW) {
      s0 = vadd(s0, vloadu(x + i));
      s1 = vadd(s1, vloadu(x + i + kW));
      s2 = vadd(s2, vloadu(x + i + 2 * kW));
      s3 = vadd(s3, vloadu(x + i + 3 * kW));
    }
    for (; i + kW <= e; i += kW) s0 = vadd(s0, vloadu(x + i));
    if (i < e) s1 = vadd(s1, vload_n(x + i, e - i));
    total = vadd(total, vadd(vadd(s0, s1), vadd(s2, s3)));
  }
  return vreduce_add(total);
}

template <bool kMax>
float reduce_extreme(const float* x, int64_t n) {
  const float init = kMax ? -__builtin_inff() : __builtin_inff();
  vf m0 = vset1(init), m1 = m0;
  vm nan = vcmp_unord(m0, m0);  // all false
  auto step = [](vf m, vf v) { return kMax ? vmax_raw(m, v) : vmin_raw(m, v); };
  int64_t i = 0;
  for (; i + 2 * kW <= n; i += 2 * kW) {
    const vf a = vloadu(x + i), b = vloadu(x + i + kW);
    nan = vm_or(nan, vm_or(vcmp_unord(a, a), vcmp_unord(b, b)));
    m0 = step(m0, a);
    m1 = step(m1, b);
  }
  for (; i + kW <= n; i += kW) {
    const vf a = vloadu(x + i);
    nan = vm_or(nan, vcmp_unord(a, a));
    m0 = step(m0, a);
  }
  if (i < n) {
    // Pad the tail with the identity so masked-off lanes never win.
    const vf a = vselect(vtail_mask(n - i), vload_n(x + i, n - i), vset1(init));
    nan = vm_or(nan, vcmp_unord(a, a));
    m0 = step(m0, a);
  }
  if (vany(nan)) return __builtin_nanf("");
  return kMax ? vreduce_max(step(m0, m1)) : vreduce_min(step(m0, m1));
}
float k_max(const float* x, int64_t n) { return reduce_extreme<true>(x, n); }
float k_min(const float* x, int64_t n) { return reduce_extreme<false>(x, n); }


// Softmax of short contiguous rows, one row at a time in ceil(d / kW) vectors: the NaN-propagating max, then
// exp(x - max) summed, then the scale (or the log of the sum subtracted).
void k_softmax_rows(float* y, const float* x, int64_t rows, int64_t d, bool log) {
  const vf zero = vset1(0.f);
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * d;
    float* yr = y + r * d;
    const vf mv = vset1(reduce_extreme<true>(xr, d));  // k_max: NaN if the row has one
    vf s = zero;
    int64_t i = 0;
    for (; i + kW <= d; i += kW) {
      const vf e = vexp(vsub(vloadu(xr + i), mv));
      if (!log) vstoreu(yr + i, e);
      s = vadd(s, e);
    }
    if (i < d) {
      const vf e = vselect(vtail_mask(d - i), vexp(vsub(vload_n(xr + i, d - i), mv)), zero);
      if (!log) vstore_n(yr + i, e, d - i);
      s = vadd(s, e);
    }
    const float sum = vreduce_add(s);
    if (log) {
      const vf ls = vset1(__builtin_logf(sum));
      for (i = 0; i + kW <= d; i += kW) vstoreu(yr + i, vsub(vsub(vloadu(xr + i), mv), ls));
      if (i < d) vstore_n(yr + i, vsub(vsub(vload_n(xr + i, d - i), mv), ls), d - i);
    } else {
      const vf inv = vset1(1.f / sum);
      for (i = 0; i + kW <= d; i += kW) vstoreu(yr + i, vmul(vloadu(yr + i), inv));
      if (i < d) vstore_n(yr + i, vmul(vload_n(yr + i, d - i), inv), d - i);
    }
  }
}
void k_softmax_rows_backward(float* gx, const float* y, const float* g, int64_t rows, int64_t d, bool log) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* yr = y + r * d;
    const float* gr = g + r * d;
    float* o = gx + r * d;
    vf s = vset1(0.f);
    int64_t i = 0;
    for (; i + kW <= d; i += kW) s = log ? vadd(s, vloadu(gr + i)) : vfmadd(vloadu(gr + i), vloadu(yr + i), s);
    if (i < d) {
      const vf gv = vload_n(gr + i, d - i);  // masked-off lanes are zero
      s = log ? vadd(s, gv) : vfmadd(gv, vload_n(yr + i, d - i), s);
    }
    const vf sv = vset1(vreduce_add(s));
    const auto out = [&](vf gv, vf yv) { return log ? vsub(gv, vmul(vexp(yv), sv)) : vmul(vsub(gv, sv), yv); };
    for (i = 0; i + kW <= d; i += kW) vstoreu(o + i, out(vloadu(gr + i), vloadu(yr + i)));
    if (i < d) vstore_n(o + i, out(vload_n(gr + i, d - i), vload_n(yr + i, d - i)), d - i);
  }
}

void fill_table(KernelTable& t) {
  t.add = &k_add;
  t.sub = &k_sub;
  t.mul = &k_mul;
  t.div = &k_div;
  t.maximum = &k_maximum;
  t.minimum = &k_minimum;
  t.add_scalar = &k_add_scalar;
  t.mul_scalar = &k_mul_scalar;
  t.axpy = &k_axpy;
  t.neg = &k_neg;
  t.exp = &k_exp;
  t.log = &k_log;
  t.sqrt = &k_sqrt;
  t.abs = &k_abs;
  t.relu = &k_relu;
  t.leaky_relu = &k_leaky_relu;
  t.softmax_rows = &k_softmax_rows;
  t.softmax_rows_backward = &k_softmax_rows_backward;
  t.leaky_relu_backward = &k_leaky_relu_backward;
  t.sigmoid = &k_sigmoid;
  t.tanh = &k_tanh;
  t.mish = &k_mish;
  t.relu_backward = &k_relu_backward;
  t.sigmoid_backward = &k_sigmoid_backward;
  t.tanh_backward = &k_tanh_backward;
  t.mish_backward = &k_mish_backward;
  t.sum = &k_sum;
  t.max = &k_max;
  t.min = &k_min;
}
