// avx512 vector primitives for the generic SIMD code (simd_elementwise.inc, simd_pack.inc). Textually included
// inside the anonymous namespace of the avx512/*.cpp files only (internal linkage, compiled with avx512 flags).

using vf = __m512;
using vm = __mmask16;
constexpr int64_t kW = 16;

inline vm vtail_mask(int64_t n) { return static_cast<vm>((1u << n) - 1u); }
inline vf vset1(float s) { return _mm512_set1_ps(s); }
inline vf vloadu(const float* p) { return _mm512_loadu_ps(p); }
inline void vstoreu(float* p, vf v) { _mm512_storeu_ps(p, v); }
inline vf vload_n(const float* p, int64_t n) { return _mm512_maskz_loadu_ps(vtail_mask(n), p); }
inline void vstore_n(float* p, vf v, int64_t n) { _mm512_mask_storeu_ps(p, vtail_mask(n), v); }
inline vf vadd(vf a, vf b) { return _mm512_add_ps(a, b); }
inline vf vsub(vf a, vf b) { return _mm512_sub_ps(a, b); }
inline vf vmul(vf a, vf b) { return _mm512_mul_ps(a, b); }
inline vf vdiv(vf a, vf b) { return _mm512_div_ps(a, b); }
inline vf vfmadd(vf a, vf b, vf c) { return _mm512_fmadd_ps(a, b, c); }
inline vf vmax_raw(vf a, vf b) { return _mm512_max_ps(a, b); }
inline vf vmin_raw(vf a, vf b) { return _mm512_min_ps(a, b); }
inline vf vsqrt(vf a) { return _mm512_sqrt_ps(a); }
inline vf vabs(vf a) { return _mm512_abs_ps(a); }
inline vf vneg(vf a) { return _mm512_xor_ps(a, _mm512_set1_ps(-0.f)); }
inline vf vround(vf a) { return _mm512_roundscale_ps(a, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC); }
inline vm vcmp_lt(vf a, vf b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
inline vm vcmp_gt(vf a, vf b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
inline vm vcmp_unord(vf a, vf b) { return _mm512_cmp_ps_mask(a, b, _CMP_UNORD_Q); }
inline vf vselect(vm m, vf a, vf b) { return _mm512_mask_blend_ps(m, b, a); }
inline vm vm_or(vm a, vm b) { return static_cast<vm>(a | b); }
inline bool vany(vm m) { return m != 0; }
// p * 2^k for integral k, rounded once: overflow gives inf, underflow denormals or zero (vscalefps).
inline vf vscale2(vf p, vf k) { return _mm512_scalef_ps(p, k); }
inline vf vfrexp(vf x, vf* m) {
  const __m512i bits = _mm512_castps_si512(x);
  *m = _mm512_castsi512_ps(
      _mm512_or_si512(_mm512_and_si512(bits, _mm512_set1_epi32(0x007fffff)), _mm512_set1_epi32(0x3f000000)));
  const __m512i e = _mm512_sub_epi32(_mm512_srli_epi32(bits, 23), _mm512_set1_epi32(126));
  return _mm512_cvtepi32_ps(e);
}
inline float vreduce_add(vf v) { return _mm512_reduce_add_ps(v); }
inline float vreduce_max(vf v) { return _mm512_reduce_max_ps(v); }
inline float vreduce_min(vf v) { return _mm512_reduce_min_ps(v); }

inline __m512i gather_index(int64_t stride) {
  return _mm512_mullo_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                            _mm512_set1_epi32(static_cast<int>(stride)));
}
/// Lanes t = base[t * stride]; stride * 15 must fit in int32 (callers check kMaxGatherStride).
inline vf vgather(const float* base, int64_t stride) { return _mm512_i32gather_ps(gather_index(stride), base, 4); }
inline vf vgather_n(const float* base, int64_t stride, int64_t n) {
  return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), vtail_mask(n), gather_index(stride), base, 4);
}
/// Lanes t = base[idx[t]].
inline vf vgather_idx(const float* base, const int32_t* idx) {
  return _mm512_i32gather_ps(_mm512_loadu_si512(idx), base, 4);
}
inline vf vgather_idx_n(const float* base, const int32_t* idx, int64_t n) {
  const vm m = vtail_mask(n);
  return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, _mm512_maskz_loadu_epi32(m, idx), base, 4);
}
