// avx2 vector primitives for the generic SIMD code (simd_elementwise.inc, simd_pack.inc). Textually included
// inside the anonymous namespace of the avx2/*.cpp files only (internal linkage, compiled with avx2 flags).

using vf = __m256;
using vm = __m256;  // all-ones lanes are true
constexpr int64_t kW = 8;

inline __m256i tail_mask_i(int64_t n) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}
inline vm vtail_mask(int64_t n) { return _mm256_castsi256_ps(tail_mask_i(n)); }
inline vf vset1(float s) { return _mm256_set1_ps(s); }
inline vf vloadu(const float* p) { return _mm256_loadu_ps(p); }
inline void vstoreu(float* p, vf v) { _mm256_storeu_ps(p, v); }
inline vf vload_n(const float* p, int64_t n) { return _mm256_maskload_ps(p, tail_mask_i(n)); }
inline void vstore_n(float* p, vf v, int64_t n) { _mm256_maskstore_ps(p, tail_mask_i(n), v); }
inline vf vadd(vf a, vf b) { return _mm256_add_ps(a, b); }
inline vf vsub(vf a, vf b) { return _mm256_sub_ps(a, b); }
inline vf vmul(vf a, vf b) { return _mm256_mul_ps(a, b); }
inline vf vdiv(vf a, vf b) { return _mm256_div_ps(a, b); }
inline vf vfmadd(vf a, vf b, vf c) { return _mm256_fmadd_ps(a, b, c); }
inline vf vmax_raw(vf a, vf b) { return _mm256_max_ps(a, b); }
inline vf vmin_raw(vf a, vf b) { return _mm256_min_ps(a, b); }
inline vf vsqrt(vf a) { return _mm256_sqrt_ps(a); }
inline vf vabs(vf a) { return _mm256_andnot_ps(_mm256_set1_ps(-0.f), a); }
inline vf vneg(vf a) { return _mm256_xor_ps(a, _mm256_set1_ps(-0.f)); }
inline vf vround(vf a) { return _mm256_round_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
inline vm vcmp_lt(vf a, vf b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
inline vm vcmp_gt(vf a, vf b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }
inline vm vcmp_unord(vf a, vf b) { return _mm256_cmp_ps(a, b, _CMP_UNORD_Q); }
inline vf vselect(vm m, vf a, vf b) { return _mm256_blendv_ps(b, a, m); }
inline vm vm_or(vm a, vm b) { return _mm256_or_ps(a, b); }
inline bool vany(vm m) { return _mm256_movemask_ps(m) != 0; }
// 2^n for integral n in [-126, 127].
inline vf vpow2i(vf k) {
  const __m256i e = _mm256_add_epi32(_mm256_cvtps_epi32(k), _mm256_set1_epi32(127));
  return _mm256_castsi256_ps(_mm256_slli_epi32(e, 23));
}
// p * 2^k for integral k in [-252, 252] and p in [0.5, 2], rounded once: 2^k applied in two halves, each a
// normal power of two, so the first product is exact; overflow gives inf, underflow denormals or zero.
inline vf vscale2(vf p, vf k) {
  const vf k1 = vround(vmul(k, vset1(0.5f)));
  return vmul(vmul(p, vpow2i(k1)), vpow2i(vsub(k, k1)));
}
inline vf vfrexp(vf x, vf* m) {
  const __m256i bits = _mm256_castps_si256(x);
  *m = _mm256_castsi256_ps(
      _mm256_or_si256(_mm256_and_si256(bits, _mm256_set1_epi32(0x007fffff)), _mm256_set1_epi32(0x3f000000)));
  const __m256i e = _mm256_sub_epi32(_mm256_srli_epi32(bits, 23), _mm256_set1_epi32(126));
  return _mm256_cvtepi32_ps(e);
}
inline __m128 half_sum(vf v) { return _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1)); }
inline float vreduce_add(vf v) {
  __m128 s = half_sum(v);
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
  return _mm_cvtss_f32(s);
}
inline float vreduce_max(vf v) {
  __m128 s = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_max_ps(s, _mm_movehl_ps(s, s));
  s = _mm_max_ss(s, _mm_shuffle_ps(s, s, 1));
  return _mm_cvtss_f32(s);
}
inline float vreduce_min(vf v) {
  __m128 s = _mm_min_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_min_ps(s, _mm_movehl_ps(s, s));
  s = _mm_min_ss(s, _mm_shuffle_ps(s, s, 1));
  return _mm_cvtss_f32(s);
}

inline __m256i gather_index(int64_t stride) {
  return _mm256_mullo_epi32(_mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), _mm256_set1_epi32(static_cast<int>(stride)));
}
/// Lanes t = base[t * stride]; stride * 7 must fit in int32 (callers check kMaxGatherStride).
inline vf vgather(const float* base, int64_t stride) { return _mm256_i32gather_ps(base, gather_index(stride), 4); }
inline vf vgather_n(const float* base, int64_t stride, int64_t n) {
  return _mm256_mask_i32gather_ps(_mm256_setzero_ps(), base, gather_index(stride), vtail_mask(n), 4);
}
/// Lanes t = base[idx[t]].
inline vf vgather_idx(const float* base, const int32_t* idx) {
  return _mm256_i32gather_ps(base, _mm256_loadu_si256(reinterpret_cast<const __m256i*>(idx)), 4);
}
inline vf vgather_idx_n(const float* base, const int32_t* idx, int64_t n) {
  const __m256i m = tail_mask_i(n);
  return _mm256_mask_i32gather_ps(_mm256_setzero_ps(), base, _mm256_maskload_epi32(idx, m), _mm256_castsi256_ps(m), 4);
}
