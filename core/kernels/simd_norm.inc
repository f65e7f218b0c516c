// The normalisation row kernels (kernel table norm_*, spec in ref/norm.h) written once over the vector
// vocabulary of simd_elementwise.inc, textually included by avx2/norm_avx2.cpp and avx512/norm_avx512.cpp
// INSIDE their anonymous namespaces (internal linkage, compiled only with that file's ISA flags). Each kernel
// is one sweep over its row(s); the SIMD results differ from the ref by float rounding only: the sums add
// float terms within blocks of kNormBlock values (2 accumulators per sum, so 32 (avx512) or 64 (avx2) terms
// per lane) and fold each block into double; affine and combine use fused multiply-adds.
// Uses vset1 vloadu vstoreu vload_n vstore_n vadd vsub vfmadd vselect vtail_mask vreduce_add.

constexpr int64_t kNormBlock = 1024;  // a multiple of 2 * kW, so only the last block has a partial vector

inline int64_t norm_block_end(int64_t b, int64_t n) { return b + kNormBlock < n ? b + kNormBlock : n; }

NormSums k_norm_stats(const float* x, float shift, int64_t n) {
  const vf sv = vset1(shift), zero = vset1(0.f);
  double s1 = 0, s2 = 0;
  for (int64_t b = 0; b < n; b += kNormBlock) {
    const int64_t e = norm_block_end(b, n);
    vf a0 = zero, a1 = zero, q0 = zero, q1 = zero;
    int64_t i = b;
    for (; i + 2 * kW <= e; i += 2 * kW) {
      const vf d0 = vsub(vloadu(x + i), sv), d1 = vsub(vloadu(x + i + kW), sv);
      a0 = vadd(a0, d0);
      a1 = vadd(a1, d1);
      q0 = vfmadd(d0, d0, q0);
      q1 = vfmadd(d1, d1, q1);
    }
    if (i + kW <= e) {
      const vf d = vsub(vloadu(x + i), sv);
      a0 = vadd(a0, d);
      q0 = vfmadd(d, d, q0);
      i += kW;
    }
    if (i < e) {  // the masked-off lanes would add -shift: zero them
      const vf d = vselect(vtail_mask(e - i), vsub(vload_n(x + i, e - i), sv), zero);
      a1 = vadd(a1, d);
      q1 = vfmadd(d, d, q1);
    }
    s1 += static_cast<double>(vreduce_add(vadd(a0, a1)));
    s2 += static_cast<double>(vreduce_add(vadd(q0, q1)));
  }
  return {s1, s2};
}

NormSums k_norm_grad_stats(const float* x, const float* gy, float m, int64_t n) {
  const vf mv = vset1(m), zero = vset1(0.f);
  double sg = 0, sgx = 0;
  for (int64_t b = 0; b < n; b += kNormBlock) {
    const int64_t e = norm_block_end(b, n);
    vf g0 = zero, g1 = zero, p0 = zero, p1 = zero;
    int64_t i = b;
    for (; i + 2 * kW <= e; i += 2 * kW) {
      const vf u0 = vloadu(gy + i), u1 = vloadu(gy + i + kW);
      g0 = vadd(g0, u0);
      g1 = vadd(g1, u1);
      p0 = vfmadd(u0, vsub(vloadu(x + i), mv), p0);
      p1 = vfmadd(u1, vsub(vloadu(x + i + kW), mv), p1);
    }
    if (i + kW <= e) {
      const vf u = vloadu(gy + i);
      g0 = vadd(g0, u);
      p0 = vfmadd(u, vsub(vloadu(x + i), mv), p0);
      i += kW;
    }
    if (i < e) {  // gy's masked-off lanes load as 0; x - m is zeroed too so a non-finite m cannot leak in
      const vf u = vload_n(gy + i, e - i);
      const vf d = vselect(vtail_mask(e - i), vsub(vload_n(x + i, e - i), mv), zero);
      g1 = vadd(g1, u);
      p1 = vfmadd(u, d, p1);
    }
    sg += static_cast<double>(vreduce_add(vadd(g0, g1)));
    sgx += static_cast<double>(vreduce_add(vadd(p0, p1)));
  }
  return {sg, sgx};
}

void k_norm_affine(float* y, const float* x, float m, float a, float c, int64_t n) {
  const vf mv = vset1(m), av = vset1(a), cv = vset1(c);
  int64_t i = 0;
  for (; i + kW <= n; i += kW) vstoreu(y + i, vfmadd(av, vsub(vloadu(x + i), mv), cv));
  if (i < n) vstore_n(y + i, vfmadd(av, vsub(vload_n(x + i, n - i), mv), cv), n - i);
}

void k_norm_combine(float* dx, const float* x, const float* gy, float m, float k1, float k2, float k3, int64_t n) {
  const vf mv = vset1(m), k1v = vset1(k1), k2v = vset1(k2), k3v = vset1(k3);
  int64_t i = 0;
  for (; i + kW <= n; i += kW)
    vstoreu(dx + i, vfmadd(k1v, vloadu(gy + i), vfmadd(k2v, vsub(vloadu(x + i), mv), k3v)));
  if (i < n) {
    const int64_t r = n - i;
    vstore_n(dx + i, vfmadd(k1v, vload_n(gy + i, r), vfmadd(k2v, vsub(vload_n(x + i, r), mv), k3v)), r);
  }
}

void fill_norm_table(KernelTable& t) {
  t.norm_stats = &k_norm_stats;
  t.norm_grad_stats = &k_norm_grad_stats;
  t.norm_affine = &k_norm_affine;
  t.norm_combine = &k_norm_combine;
}
