// Reference GEMM, a template over float/double: the specification of KernelTable::sgemm, the f64 matmul of
// the ops (gradcheck), and the scalar table's sgemm (through the blocked driver's scalar micro-kernel, not
// this loop).
#pragma once

#include <cstdint>

namespace kg::ref {

/// C(M,N) = alpha * op(A)(M,K) * op(B)(K,N) + beta * C, row-major; op(A)(i,p) = trans_a ? A[p*lda+i] :
/// A[i*lda+p]. beta == 0 overwrites C without reading it (NaN in C is ignored). Accumulates each dot product
/// in T, k ascending.
template <class T>
void gemm_ref(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, T alpha, const T* A, int64_t lda,
              const T* B, int64_t ldb, T beta, T* C, int64_t ldc) {
  for (int64_t i = 0; i < M; ++i) {
    for (int64_t j = 0; j < N; ++j) {
      T acc = 0;
      for (int64_t p = 0; p < K; ++p) {
        const T a = trans_a ? A[p * lda + i] : A[i * lda + p];
        const T b = trans_b ? B[j * ldb + p] : B[p * ldb + j];
        acc += a * b;
      }
      T& c = C[i * ldc + j];
      c = beta == T(0) ? alpha * acc : alpha * acc + beta * c;
    }
  }
}

}  // namespace kg::ref
