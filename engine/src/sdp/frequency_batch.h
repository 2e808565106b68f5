#pragma once
// Internal: batched (SIMD across blocks) kernels of the frequency blocks' per-iteration work.
// One lane per sample of a batch of consecutive samples of the same structure; the formulas are
// those of FrequencyBlock (frequency_block.cpp), written for lanes. See docs/SOLVER.md.

#include "lanes.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include <cmath>
#include <complex>
#include <cstring>
#include <vector>

namespace fdtune::sdp::detail::batch {

using lanes::C;
using lanes::CMat;
using lanes::kLanes;
using lanes::RMat;
using lanes::V;
using cd = std::complex<double>;

/// Extra direction s of a block's top-left corner as its nonzeros (row a, column c, value g).
struct Nonzero {
  int a, c;
  cd g;
};
using Extras = std::vector<std::vector<Nonzero>>;

// Two-source lane shuffle with constant indices: GCC's __builtin_shuffle (a mask vector I of the
// lane type's width), clang's __builtin_shufflevector (the indices as arguments).
#if defined(__clang__)
#define FDTUNE_SHUFFLE(a, b, ...) __builtin_shufflevector(a, b, __VA_ARGS__)
#else
#define FDTUNE_SHUFFLE(a, b, ...) __builtin_shuffle(a, b, I{__VA_ARGS__})
#endif

/// In place: the 8×8 transpose of r (r[i] lane j ↔ r[j] lane i), 24 two-source shuffles.
inline void transpose8(V r[kLanes]) {
  static_assert(kLanes == 8, "the transpose is written for 8 lanes");
#if !defined(__clang__)
  typedef long long I __attribute__((vector_size(kLanes * sizeof(long long))));
#endif
  V t[8], u[8];
  for (int i = 0; i < 8; i += 2) {  // pairs of rows: even and odd columns interleaved
    t[i] = FDTUNE_SHUFFLE(r[i], r[i + 1], 0, 8, 2, 10, 4, 12, 6, 14);
    t[i + 1] = FDTUNE_SHUFFLE(r[i], r[i + 1], 1, 9, 3, 11, 5, 13, 7, 15);
  }
  for (int i = 0; i < 8; i += 4)  // quadruples of rows
    for (int h = 0; h < 2; ++h) {
      u[i + h] = FDTUNE_SHUFFLE(t[i + h], t[i + 2 + h], 0, 1, 8, 9, 4, 5, 12, 13);
      u[i + 2 + h] = FDTUNE_SHUFFLE(t[i + h], t[i + 2 + h], 2, 3, 10, 11, 6, 7, 14, 15);
    }
  // u[0..3]: rows 0-3 at columns {0,4}, {1,5}, {2,6}, {3,7}; u[4..7] the same for rows 4-7
  for (int c = 0; c < 4; ++c) {
    r[c] = FDTUNE_SHUFFLE(u[c], u[4 + c], 0, 1, 2, 3, 8, 9, 10, 11);
    r[c + 4] = FDTUNE_SHUFFLE(u[c], u[4 + c], 4, 5, 6, 7, 12, 13, 14, 15);
  }
}
#undef FDTUNE_SHUFFLE

/// at(k) lane l = src[l][k] for k in [0, n): whole 8×8 tiles by transposes, the rest scalar.
template <typename At>
void gather_rows(int n, const double* const* src, At&& at) {
  int k = 0;
  for (; k + kLanes <= n; k += kLanes) {
    V r[kLanes];
    for (int l = 0; l < kLanes; ++l) std::memcpy(&r[l], src[l] + k, sizeof(V));
    transpose8(r);
    for (int c = 0; c < kLanes; ++c) at(k + c) = r[c];
  }
  for (; k < n; ++k) {
    double v[kLanes];
    for (int l = 0; l < kLanes; ++l) v[l] = src[l][k];
    std::memcpy(&at(k), v, sizeof v);
  }
}
/// dst[l][k] = at(k) lane l for k in [0, n) and the lanes l < count.
template <typename At>
void scatter_rows(int n, double* const* dst, int count, At&& at) {
  int k = 0;
  for (; k + kLanes <= n; k += kLanes) {
    V r[kLanes];
    for (int c = 0; c < kLanes; ++c) r[c] = at(k + c);
    transpose8(r);
    for (int l = 0; l < count; ++l) std::memcpy(dst[l] + k, &r[l], sizeof(V));
  }
  for (; k < n; ++k) {
    const V v = at(k);
    for (int l = 0; l < count; ++l) dst[l][k] = v[l];
  }
}
/// The k-th double of a complex lane matrix's column-major data (real and imaginary parts
/// interleaved, as in std::complex arrays).
template <int R, int Cc>
V& part(CMat<R, Cc>& M, int k) {
  return k & 1 ? M.a[k >> 1].im : M.a[k >> 1].re;
}

/// M lane l = the column-major complex matrix at src[l].
template <int R, int Cc>
void gather(CMat<R, Cc>& M, const cd* const* src) {
  const double* s[kLanes];
  for (int l = 0; l < kLanes; ++l) s[l] = reinterpret_cast<const double*>(src[l]);
  gather_rows(2 * R * Cc, s, [&](int k) -> V& { return part(M, k); });
}

inline C splat(const cd& z) { return {lanes::splat(z.real()), lanes::splat(z.imag())}; }

using lanes::HMat;
/// H = the lower triangle and real diagonal of the Hermitian M; kStream: by non-temporal stores
/// (lanes::stream, for records the pass does not read back).
template <bool kStream = false, int N>
void pack(const CMat<N, N>& M, HMat<N>& H) {
  const auto put = [](V& dst, const V& v) {
    if constexpr (kStream) lanes::stream(dst, v);
    else dst = v;
  };
  int k = 0;
  for (int j = 0; j < N; ++j) {
    put(H.d[j], M(j, j).re);
    for (int i = j + 1; i < N; ++i, ++k) {
      put(H.o[k].re, M(i, j).re);
      put(H.o[k].im, M(i, j).im);
    }
  }
}
/// M = the Hermitian matrix packed in H.
template <int N>
void unpack(const HMat<N>& H, CMat<N, N>& M) {
  int k = 0;
  for (int j = 0; j < N; ++j) {
    M(j, j) = C{H.d[j], V{}};
    for (int i = j + 1; i < N; ++i) {
      M(i, j) = H.o[k];
      M(j, i) = lanes::conj(H.o[k]);
      ++k;
    }
  }
}
/// Entry (i, j) of M, so that the kernels below read a full or a packed Hermitian operand alike.
template <int N>
inline const C& entry(const CMat<N, N>& M, int i, int j) {
  return M(i, j);
}
/// Entry (i, j) of the Hermitian matrix packed in H (the value unpack gives it).
template <int N>
inline C entry(const HMat<N>& H, int i, int j) {
  if (i == j) return C{H.d[i], V{}};
  const int r = i > j ? i : j, c = i > j ? j : i;
  const C& v = H.o[c * (2 * N - c - 1) / 2 + (r - c - 1)];  // column c's strict lower part starts there
  return i > j ? v : lanes::conj(v);
}
/// A += the Hermitian matrix packed in H (the same sums as with its unpacked copy).
template <int N>
void add_packed(const HMat<N>& H, CMat<N, N>& A) {
  for (int j = 0; j < N; ++j)
    for (int i = 0; i < N; ++i) A(i, j) = A(i, j) + entry(H, i, j);
}
template <int N>
CMat<N, N> unpacked(const HMat<N>& H) {
  CMat<N, N> M;
  unpack(H, M);
  return M;
}

/// Lane-wise square root (one instruction with AVX-512; the scalar loop, element by element,
/// otherwise: the same correctly rounded values).
inline V sqrt(const V& v) {
#if defined(__AVX512F__)
  return (V)_mm512_sqrt_pd((__m512d)v);
#else
  double r[kLanes];
  for (int l = 0; l < kLanes; ++l) r[l] = std::sqrt(v[l]);
  V out;
  std::memcpy(&out, r, sizeof r);
  return out;
#endif
}
/// The lanes of a pivot d that are not > 0 (or NaN): ok[l] = false and d[l] = 1 (a unit pivot
/// keeps the other lanes finite).
inline void positive_or_one(V& d, bool ok[kLanes]) {
#if defined(__AVX512F__)
  if (_mm512_cmp_pd_mask((__m512d)d, _mm512_setzero_pd(), _CMP_GT_OQ) == 0xFF) return;
#endif
  for (int l = 0; l < kLanes; ++l)
    if (!(d[l] > 0)) {
      ok[l] = false;
      d[l] = 1.0;
    }
}

/// s -= a b (the entry update of mul_sub).
inline void fms(C& s, const C& a, const C& b) {
  s.re -= a.re * b.re - a.im * b.im;
  s.im -= a.re * b.im + a.im * b.re;
}
/// P = A B (Sub: P -= A B), N×N lanes. Even N: 2×2 output tiles, each loaded A(i, k), B(k, j)
/// used twice (the sums and their order per entry are those of the plain loop).
template <int N, bool Sub>
void product(const CMat<N, N>& A, const CMat<N, N>& B, CMat<N, N>& P) {
  auto start = [&](int i, int j) { return Sub ? P(i, j) : lanes::zero(); };
  auto update = [](C& s, const C& a, const C& b) {
    if constexpr (Sub) fms(s, a, b);
    else lanes::fma(s, a, b);
  };
  if constexpr (N % 2 == 0) {
    for (int j = 0; j < N; j += 2)
      for (int i = 0; i < N; i += 2) {
        C s00 = start(i, j), s10 = start(i + 1, j), s01 = start(i, j + 1), s11 = start(i + 1, j + 1);
        for (int k = 0; k < N; ++k) {
          const C a0 = A(i, k), a1 = A(i + 1, k), b0 = B(k, j), b1 = B(k, j + 1);
          update(s00, a0, b0);
          update(s10, a1, b0);
          update(s01, a0, b1);
          update(s11, a1, b1);
        }
        P(i, j) = s00;
        P(i + 1, j) = s10;
        P(i, j + 1) = s01;
        P(i + 1, j + 1) = s11;
      }
  } else {
    for (int j = 0; j < N; ++j)
      for (int i = 0; i < N; ++i) {
        C s = start(i, j);
        for (int k = 0; k < N; ++k) update(s, A(i, k), B(k, j));
        P(i, j) = s;
      }
  }
}
/// P = A[:I, :] B[:, :J], the top-left I × J corner of A B (inner size K, the columns of A).
template <int I, int J, int RA, int K, int CB>
void corner_product(const CMat<RA, K>& A, const CMat<K, CB>& B, CMat<I, J>& P) {
  static_assert(I <= RA && J <= CB, "corner larger than the product");
  for (int j = 0; j < J; ++j)
    for (int i = 0; i < I; ++i) {
      C v = lanes::zero();
      for (int m = 0; m < K; ++m) lanes::fma(v, A(i, m), B(m, j));
      P(i, j) = v;
    }
}
/// P = A B (N×N lanes).
template <int N>
void mul(const CMat<N, N>& A, const CMat<N, N>& B, CMat<N, N>& P) {
  product<N, false>(A, B, P);
}
/// D -= A B (N×N lanes).
template <int N>
void mul_sub(const CMat<N, N>& A, const CMat<N, N>& B, CMat<N, N>& D) {
  product<N, true>(A, B, D);
}

/// Index of entry (i, j), i ≥ j, of an n×n lower triangle packed column by column.
constexpr int lower_index(int n, int i, int j) { return j * n - j * (j - 1) / 2 + (i - j); }
/// P = L's lower triangle packed column by column (n (n + 1) / 2 lanes; L column-major n×n).
template <int NE>
void pack_lower(const V* L, V* P) {
  for (int j = 0; j < NE; ++j)
    for (int i = j; i < NE; ++i) P[lower_index(NE, i, j)] = L[i + NE * j];
}
/// y = (L L^T)^-1 r lane by lane; L lower triangular, packed by pack_lower, with the reciprocals
/// 1 / L(j, j) on its diagonal (as FrequencySchur::eliminate leaves it).
template <int NE>
void llt_solve(const V* L, const V* r, V* y) {
  for (int s = 0; s < NE; ++s) {
    V v = r[s];
    for (int k = 0; k < s; ++k) v -= L[lower_index(NE, s, k)] * y[k];
    y[s] = v * L[lower_index(NE, s, s)];
  }
  for (int s = NE - 1; s >= 0; --s) {
    V v = y[s];
    for (int k = s + 1; k < NE; ++k) v -= L[lower_index(NE, k, s)] * y[k];
    y[s] = v * L[lower_index(NE, s, s)];
  }
}

/// rg -= H_ul H_ll^-1 r, lane by lane (L the lower Cholesky factor of H_ll as llt_solve takes it, Hul the D2 × NE
/// column-major H_ul): the local variables' elimination from a right-hand side.
template <int D2, int NE>
void subtract_local(const V* L, const V* Hul, const V* r, V* rg) {
  V y[NE];
  llt_solve<NE>(L, r, y);
  for (int s = 0; s < NE; ++s)
    for (int t = 0; t < D2; ++t) rg[t] -= Hul[t + D2 * s] * y[s];
}

/// In place: the lower Cholesky factor of the lanes' Hermitian L (its lower triangle is read);
/// dinv[j] = 1 / L(j, j). ok[l] = false where lane l is not positive definite (that lane
/// continues with unit pivots, so everything stays finite).
template <int N>
void cholesky_in_place(CMat<N, N>& L, V* dinv, bool ok[kLanes]) {
  for (int j = 0; j < N; ++j) {
    V d = L(j, j).re;
    for (int k = 0; k < j; ++k) d -= L(j, k).re * L(j, k).re + L(j, k).im * L(j, k).im;
    positive_or_one(d, ok);
    const V ljj = sqrt(d);
    const V inv = 1.0 / ljj;
    dinv[j] = inv;
    for (int i = j + 1; i < N; ++i) {
      C v = L(i, j);
      for (int k = 0; k < j; ++k) {  // v -= L(i,k) conj(L(j,k))
        v.re -= L(i, k).re * L(j, k).re + L(i, k).im * L(j, k).im;
        v.im -= L(i, k).im * L(j, k).re - L(i, k).re * L(j, k).im;
      }
      L(i, j) = inv * v;
    }
    L(j, j) = C{ljj, V{}};
  }
}

/// ok[l] = whether lane l's A + alpha D is positive definite (Hermitian A, full or packed, and D;
/// a Cholesky test on the lower triangle).
template <class M, int N>
void definite(const M& A, const CMat<N, N>& D, double alpha, bool ok[kLanes]) {
  const V a = lanes::splat(alpha);
  CMat<N, N> L;
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i) L(i, j) = entry(A, i, j) + a * D(i, j);
  V dinv[N];
  cholesky_in_place(L, dinv, ok);
}

/// HKM Schur pieces of frequency blocks of shape (N, R, Q) (N = nz + Q; group coordinates
/// u = [vec Re U; vec Im U] (D2 = 2 R Q), then γ at index D2).
template <int N, int R, int Q>
struct FrequencySchur {
  static constexpr int NZ = N - Q, RQ = R * Q, D2 = 2 * RQ, G = D2 + 1, NE = NZ * NZ;
  using Acc = RMat<G, G>;

  /// acc += the block's H_uu on and below the diagonal (and with gamma its γ row and column); with local directions
  /// (H2: the NE = nz² Hermitian basis of Γ) cross = H_ul (D2 × NE) and Hll = H_ll. kAssign: acc's
  /// D2 × D2 part on and below the diagonal = H_uu instead (every entry there is written once; the
  /// same values as += on zeros), the γ row and column still added to.
  template <bool kAssign = false>
  static void add(const CMat<N, N>& Si, const CMat<N, N>& Z, const CMat<N, R>& K, const Extras& ex, bool gamma,
                  Acc& acc, RMat<D2, NE>* cross, RMat<NE, NE>* Hll) {
    using lanes::fma;
    using lanes::fma_ca;
    using lanes::zero;
    // (a - x is a + (-x) exactly, so adding the negated terms gives the values subtracting them did)
    auto put = [](V& entry, const V& v) {
      if constexpr (kAssign) entry = v;
      else entry += v;
    };
    // TS = S^-1 K, TZ = Z K (N × R): their last Q rows are P1 = E^T S^-1 K and P2 = E^T Z K,
    // their first NZ rows the cross terms' S^-1_1: K and Z_1: K.
    CMat<N, R> TS, TZ;
    for (int i = 0; i < R; ++i)
      for (int n = 0; n < N; ++n) {
        C z = zero(), s = zero();
        for (int m = 0; m < N; ++m) {
          fma(z, Z(n, m), K(m, i));
          fma(s, Si(n, m), K(m, i));
        }
        TZ(n, i) = z;
        TS(n, i) = s;
      }
    auto P1 = [&](int b, int i) -> const C& { return TS(NZ + b, i); };
    auto P2 = [&](int b, int i) -> const C& { return TZ(NZ + b, i); };
    CMat<R, R> R2, R4;  // K^H Z K, K^H S^-1 K: Hermitian, the lower triangle formed and mirrored
    for (int ii = 0; ii < R; ++ii)
      for (int i = ii; i < R; ++i) {
        C z = zero(), s = zero();
        for (int n = 0; n < N; ++n) {
          fma_ca(z, K(n, i), TZ(n, ii));
          fma_ca(s, K(n, i), TS(n, ii));
        }
        R2(i, ii) = z;
        R4(i, ii) = s;
        if (i != ii) {
          R2(ii, i) = lanes::conj(z);
          R4(ii, i) = lanes::conj(s);
        } else {
          R2(i, i).im = V{};
          R4(i, i).im = V{};
        }
      }
    // Column pair (b, bb): A(i, ii) = P2(bb,i) P1(b,ii) + P1(bb,i) P2(b,ii),
    // C(i, ii) = R1(b,bb) R2(ii,i) + R3(b,bb) R4(ii,i); real Hessian blocks as in schur_t.
    for (int bb = 0; bb < Q; ++bb)
      for (int b = bb; b < Q; ++b) {
        const C r1 = Si(NZ + b, NZ + bb), r3 = Z(NZ + b, NZ + bb);
        for (int ii = 0; ii < R; ++ii)
          for (int i = 0; i < R; ++i) {
            C A = P2(bb, i) * P1(b, ii);
            fma(A, P1(bb, i), P2(b, ii));
            C Cv = r1 * R2(ii, i);
            fma(Cv, r3, R4(ii, i));
            // Only on and below acc's diagonal (its callers read nothing above it): of the
            // (Re, Re) and (Im, Im) blocks the (b, bb) ones for b > bb and the lower half of the
            // diagonal ones; of the (Im, Re) blocks both (b, bb) and (bb, b).
            if (b != bb || i >= ii) {
              put(acc(R * b + i, R * bb + ii), Cv.re + A.re);
              put(acc(RQ + R * b + i, RQ + R * bb + ii), Cv.re - A.re);
            }
            put(acc(RQ + R * b + i, R * bb + ii), -(Cv.im + A.im));
            if (b != bb) put(acc(RQ + R * bb + ii, R * b + i), -(A.im - Cv.im));  // -(conj(C)^T - A^T)
          }
      }
    const int ne = static_cast<int>(ex.size());
    if (ne == 0) return;
    // Cross terms with the top-left directions (see schur_t): Z_1: K = TZ(a, ·), S^-1_1: K = TS(a, ·).
    for (int s = 0; s < ne; ++s) {
      CMat<Q, R> Mv;
      Mv.set_zero();
      for (const Nonzero& nzv : ex[s]) {
        const C g = splat(nzv.g);
        for (int i = 0; i < R; ++i)
          for (int b = 0; b < Q; ++b) {
            C t = Si(NZ + b, nzv.a) * TZ(nzv.c, i);
            fma(t, Z(NZ + b, nzv.a), TS(nzv.c, i));
            fma(Mv(b, i), g, t);
          }
      }
      V crow[D2];
      for (int b = 0; b < Q; ++b)
        for (int i = 0; i < R; ++i) {
          crow[i + R * b] = Mv(b, i).re;
          crow[RQ + i + R * b] = -Mv(b, i).im;
        }
      if (gamma) {
        for (int t = 0; t < D2; ++t) {
          acc(t, D2) += crow[t];
          acc(D2, t) += crow[t];
        }
      } else {
        for (int t = 0; t < D2; ++t) (*cross)(t, s) = crow[t];
      }
      for (int s2 = 0; s2 < ne; ++s2) {
        C e = zero();
        for (const Nonzero& x : ex[s])
          for (const Nonzero& y : ex[s2]) fma(e, splat(y.g * x.g), Si(y.c, x.a) * Z(x.c, y.a));
        if (gamma) {
          acc(D2, D2) += e.re;
        } else {
          (*Hll)(s2, s) = e.re;
        }
      }
    }
    if (!gamma)
      for (int c = 0; c < NE; ++c)
        for (int a = c + 1; a < NE; ++a) {
          const V v = 0.5 * (Hll->a[a + NE * c] + Hll->a[c + NE * a]);
          (*Hll)(a, c) = v;
          (*Hll)(c, a) = v;
        }
  }

  /// Local elimination: Hll = L L^T in place (lower, with 1 / L(j, j) on the diagonal: the form
  /// llt_solve takes), acc[:D2, :D2] -= cross Hll^-1 cross^T = C C^T with C = cross L^-T, on and
  /// below the diagonal (the caller mirrors acc; above it, in the diagonal 4 × 4 tiles, acc is
  /// changed too). ok[l] = false for lanes whose Hll is not positive definite (their factor is
  /// continued with a unit pivot so that the other lanes stay finite).
  static void eliminate(RMat<NE, NE>& L, const RMat<D2, NE>& cross, Acc& acc, bool ok[kLanes]) {
    static_assert(D2 % 4 == 0, "the downdate works on 4 x 4 tiles");
    for (int j = 0; j < NE; ++j) {
      V d = L(j, j);
      for (int k = 0; k < j; ++k) d -= L(j, k) * L(j, k);
      positive_or_one(d, ok);
      const V inv = 1.0 / sqrt(d);
      L(j, j) = inv;
      for (int i = j + 1; i < NE; ++i) {
        V v = L(i, j);
        for (int k = 0; k < j; ++k) v -= L(i, k) * L(j, k);
        L(i, j) = v * inv;
      }
      for (int i = 0; i < j; ++i) L(i, j) = V{};
    }
    RMat<D2, NE> C;  // C = cross L^-T, four rows at a time (L's entries loaded once per four)
    for (int t0 = 0; t0 < D2; t0 += 4)
      for (int s = 0; s < NE; ++s) {
        V v[4];
        for (int i = 0; i < 4; ++i) v[i] = cross(t0 + i, s);
        for (int k = 0; k < s; ++k) {
          const V l = L(s, k);
          for (int i = 0; i < 4; ++i) v[i] -= l * C(t0 + i, k);
        }
        for (int i = 0; i < 4; ++i) C(t0 + i, s) = v[i] * L(s, s);
      }
    // acc -= C C^T by 4 × 4 tiles held in registers (each acc entry read and written once).
    for (int c0 = 0; c0 < D2; c0 += 4)
      for (int r0 = c0; r0 < D2; r0 += 4) {
        V t[4][4];
        for (int j = 0; j < 4; ++j)
          for (int i = 0; i < 4; ++i) t[j][i] = acc(r0 + i, c0 + j);
        for (int s = 0; s < NE; ++s) {
          V a[4], b[4];
          for (int i = 0; i < 4; ++i) {
            a[i] = C(r0 + i, s);
            b[i] = C(c0 + i, s);
          }
          for (int j = 0; j < 4; ++j)
            for (int i = 0; i < 4; ++i) t[j][i] -= a[i] * b[j];
        }
        for (int j = 0; j < 4; ++j)
          for (int i = 0; i < 4; ++i) acc(r0 + i, c0 + j) = t[j][i];
      }
  }
};

/// The two halves of a direction for frequency blocks of shape (N, R, Q) (formulas of the core's
/// block-by-block path and FrequencyBlock::apply_t/adjoint_t).
/// X = L^-1, L the lower Cholesky factor of the lanes' Hermitian A (its lower triangle); ok[l] =
/// false where lane l's A is not positive definite.
template <int N>
void cholesky_inverse(const CMat<N, N>& A, CMat<N, N>& X, bool ok[kLanes]) {
  CMat<N, N> L;
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i) L(i, j) = A(i, j);
  V dinv[N];
  cholesky_in_place(L, dinv, ok);
  X.set_zero();
  for (int j = 0; j < N; ++j) {
    X(j, j) = C{dinv[j], V{}};
    for (int i = j + 1; i < N; ++i) {
      C v = lanes::zero();
      for (int k = j; k < i; ++k) lanes::fma(v, L(i, k), X(k, j));
      X(i, j) = (-dinv[i]) * v;
    }
  }
}

/// P = X^H X for lower-triangular X (Hermitian, real diagonal).
template <int N>
void gram_lower(const CMat<N, N>& X, CMat<N, N>& P) {
  for (int j = 0; j < N; ++j)
    for (int i = j; i < N; ++i) {
      C s = lanes::zero();
      for (int k = i; k < N; ++k) lanes::fma_ca(s, X(k, i), X(k, j));
      if (i == j) s.im = V{};
      P(i, j) = s;
      P(j, i) = lanes::conj(s);
    }
}

/// The smallest eigenvalue and the largest eigenvalue magnitude of the lanes' Hermitian A (its
/// full storage): cyclic Jacobi sweeps on a copy, eigenvalues only, until the off-diagonal part
/// is below 1e-15 of the Frobenius norm in every lane (at most 16 sweeps; a 6 × 6 takes 5-7).
/// Each rotation first turns a_pq real by a diagonal phase, then zeroes it by a real rotation.
template <int N>
void eigenvalue_range(const CMat<N, N>& A0, V& lmin, V& amax) {
  CMat<N, N> A = A0;
  const V zero{}, one = lanes::splat(1.0);
  V fro{};
  for (int e = 0; e < N * N; ++e) fro += A.a[e].re * A.a[e].re + A.a[e].im * A.a[e].im;
  const V tol = 1e-30 * fro;
  for (int sweep = 0; sweep < 16; ++sweep) {
    V off{};
    for (int p = 0; p < N; ++p)
      for (int q = p + 1; q < N; ++q) off += A(q, p).re * A(q, p).re + A(q, p).im * A(q, p).im;
    bool done = true;
    for (int l = 0; l < kLanes; ++l) done = done && !(2 * off[l] > tol[l]);
    if (done) break;
    for (int p = 0; p < N - 1; ++p)
      for (int q = p + 1; q < N; ++q) {
        const C w = A(q, p);  // = conj(a_pq)
        const V r2 = w.re * w.re + w.im * w.im;
        const auto live = r2 > zero;
        const V r = sqrt(r2);
        const V ure = live ? w.re / r : one, uim = live ? w.im / r : zero;  // conj(a_pq / |a_pq|)
        const V app = A(p, p).re, aqq = A(q, q).re;
        const V theta = (aqq - app) / (2.0 * r);
        const V at = theta < zero ? -theta : theta;
        const V tt = (theta < zero ? -one : one) / (at + sqrt(theta * theta + one));
        const V t = live && at < lanes::splat(1e150) ? tt : zero;
        const V c = one / sqrt(t * t + one), sn = t * c;
        for (int k = 0; k < N; ++k) {
          if (k == p || k == q) continue;
          const C x = A(k, p);
          const C y = A(k, q) * C{ure, uim};
          const C xn = c * x - sn * y, yn = sn * x + c * y;
          A(k, p) = xn;
          A(k, q) = yn;
          A(p, k) = lanes::conj(xn);
          A(q, k) = lanes::conj(yn);
        }
        A(p, p) = C{app - t * r, zero};
        A(q, q) = C{aqq + t * r, zero};
        A(p, q) = lanes::zero();
        A(q, p) = lanes::zero();
      }
  }
  lmin = A(0, 0).re;
  amax = lmin < zero ? -lmin : lmin;
  for (int i = 1; i < N; ++i) {
    const V d = A(i, i).re, ad = d < zero ? -d : d;
    lmin = d < lmin ? d : lmin;
    amax = ad > amax ? ad : amax;
  }
}

/// Re tr(A B) for Hermitian B (Σ Re A_ij conj B_ij, column by column), lane by lane; A full or
/// packed.
template <class M, int N>
V real_trace(const M& A, const CMat<N, N>& B) {
  V s{};
  for (int j = 0; j < N; ++j)
    for (int i = 0; i < N; ++i) {
      const C a = entry(A, i, j);
      s += a.re * B(i, j).re + a.im * B(i, j).im;
    }
  return s;
}
/// Σ |M_ij|², lane by lane.
template <int N>
V squared_norm(const CMat<N, N>& M) {
  return real_trace(M, M);
}

/// The lanes' Hermitian part of M, in place.
template <int N>
void hermitian_part(CMat<N, N>& M) {
  for (int c = 0; c < N; ++c) {
    M(c, c).im = V{};
    for (int r = c + 1; r < N; ++r) {
      const C v = lanes::splat(0.5) * (M(r, c) + lanes::conj(M(c, r)));
      M(r, c) = v;
      M(c, r) = lanes::conj(v);
    }
  }
}

template <int N, int R, int Q>
struct FrequencyDirection {
  static constexpr int NZ = N - Q, RQ = R * Q, D2 = 2 * RQ, G = D2 + 1, NE = NZ * NZ;

  /// Predictor: W = -Z - S^-1 Rp Z; rg += 𝒜*(W) (and γ); gl = the local part.
  static void rhs_predictor(const CMat<N, N>& Si, const CMat<N, N>& Z, const CMat<N, N>& Rp, const CMat<N, R>& K,
                            const Extras& ex, bool gamma, CMat<N, N>& W, V* rg, V* gl) {
    for (int e = 0; e < N * N; ++e) W.a[e] = lanes::zero() - Z.a[e];
    CMat<N, N> M;
    mul(Si, Rp, M);
    mul_sub(M, Z, W);
    adjoint(W, K, ex, gamma, rg, gl);
  }
  /// rg += Re tr(E_t W) over the group coordinates; gl[s] = Re tr(G_s W) (or the γ coordinate).
  static void adjoint(const CMat<N, N>& W, const CMat<N, R>& K, const Extras& ex, bool gamma, V* rg, V* gl) {
    CMat<Q, N> Wq;
    for (int n = 0; n < N; ++n)
      for (int b = 0; b < Q; ++b) Wq(b, n) = W(NZ + b, n) + lanes::conj(W(n, NZ + b));
    adjoint_u<false>(Wq, K, rg);
    for (size_t s = 0; s < ex.size(); ++s) {
      C acc = lanes::zero();
      for (const Nonzero& e : ex[s]) lanes::fma(acc, splat(e.g * 0.5), W(e.c, e.a) + lanes::conj(W(e.a, e.c)));
      if (gamma) {
        rg[D2] += acc.re;
      } else {
        gl[s] = acc.re;
      }
    }
  }
  /// rg ± 𝒜_u*(W) (Sub: minus) from Wq(b, n) = W(NZ + b, n) + conj(W(n, NZ + b)), the only parts
  /// of W that 𝒜_u* reads.
  template <bool Sub>
  static void adjoint_u(const CMat<Q, N>& Wq, const CMat<N, R>& K, V* rg) {
    for (int i = 0; i < R; ++i)
      for (int b = 0; b < Q; ++b) {
        C m = lanes::zero();
        for (int n = 0; n < N; ++n) lanes::fma(m, Wq(b, n), K(n, i));
        if constexpr (Sub) {
          rg[i + R * b] -= m.re;
          rg[RQ + i + R * b] += m.im;
        } else {
          rg[i + R * b] += m.re;
          rg[RQ + i + R * b] -= m.im;
        }
      }
  }
  /// H_lu du from S^-1 and Z (no stored H_ul): out[s] = Re tr(G_s S^-1 A_u Z), A_u the linear
  /// part at (du, 0). The local directions G_s (ex) lie in the top-left NZ × NZ corner, so only
  /// that corner of the product is formed: (NZ × N)(N × NZ) after the NZ rows of S^-1 A_u.
  static void local_part(const CMat<N, N>& Si, const CMat<N, N>& Au, const CMat<N, N>& Z, const Extras& ex, V* out) {
    CMat<NZ, N> P;
    corner_product(Si, Au, P);
    CMat<NZ, NZ> T;
    corner_product(P, Z, T);
    for (size_t s = 0; s < ex.size(); ++s) {
      C acc = lanes::zero();
      for (const Nonzero& e : ex[s]) lanes::fma(acc, splat(e.g * 0.5), T(e.c, e.a) + lanes::conj(T(e.a, e.c)));
      out[s] = acc.re;
    }
  }
  /// rg -= H_ul H_ll^-1 r from S^-1 and Z (no stored H_ul; L the factor of H_ll as llt_solve takes
  /// it): with y = H_ll^-1 r and Y = Σ_s y_s G_s (top-left NZ × NZ), H_ul y = 𝒜_u*(S^-1 Y Z), of
  /// which 𝒜_u* reads the last Q rows and columns.
  static void subtract_local_from_sz(const V* L, const CMat<N, N>& Si, const CMat<N, N>& Z, const CMat<N, R>& K,
                                     const Extras& ex, const V* r, V* rg) {
    V y[NE];
    llt_solve<NE>(L, r, y);
    CMat<NZ, NZ> Y;
    Y.set_zero();
    for (size_t s = 0; s < ex.size(); ++s)
      for (const Nonzero& e : ex[s]) Y(e.a, e.c) = Y(e.a, e.c) + y[s] * splat(e.g);
    CMat<N, NZ> SY;  // S^-1[:, :NZ] Y
    for (int j = 0; j < NZ; ++j)
      for (int i = 0; i < N; ++i) {
        C v = lanes::zero();
        for (int m = 0; m < NZ; ++m) lanes::fma(v, Si(i, m), Y(m, j));
        SY(i, j) = v;
      }
    CMat<Q, N> Wq;  // (S^-1 Y Z)(NZ + b, n) + conj((S^-1 Y Z)(n, NZ + b)), as adjoint's wq
    for (int n = 0; n < N; ++n)
      for (int b = 0; b < Q; ++b) {
        C row = lanes::zero(), col = lanes::zero();
        for (int m = 0; m < NZ; ++m) {
          lanes::fma(row, SY(NZ + b, m), Z(m, n));
          lanes::fma(col, SY(n, m), Z(m, NZ + b));
        }
        Wq(b, n) = row + lanes::conj(col);
      }
    adjoint_u<true>(Wq, K, rg);
  }
  /// dZ = herm(dZ - S^-1 A Z) in place (dZ holding W) for the complete linear part A.
  static void back_into(const CMat<N, N>& Si, const CMat<N, N>& Z, const CMat<N, N>& A, CMat<N, N>& dZ) {
    CMat<N, N> M;
    mul(Si, A, M);
    mul_sub(M, Z, dZ);
    hermitian_part(dZ);
  }
  /// A += the linear part at (u, l): the coupling [0 | K U] + its adjoint, then the extras.
  static void add_linear(const CMat<N, R>& K, const Extras& ex, bool gamma, const V* u, const V* l, CMat<N, N>& A) {
    add_coupling(K, u, A);
    add_extras(ex, gamma, u, l, A);
  }
  /// A += [0 | K U] + its adjoint.
  static void add_coupling(const CMat<N, R>& K, const V* u, CMat<N, N>& A) {
    for (int b = 0; b < Q; ++b)
      for (int n = 0; n < N; ++n) {
        C v = lanes::zero();
        for (int i = 0; i < R; ++i) lanes::fma(v, K(n, i), C{u[i + R * b], u[RQ + i + R * b]});
        A(n, NZ + b) = A(n, NZ + b) + v;
        A(NZ + b, n) = A(NZ + b, n) + lanes::conj(v);
      }
  }
  /// A += the extras' directions (γ from u, or l).
  static void add_extras(const Extras& ex, bool gamma, const V* u, const V* l, CMat<N, N>& A) {
    for (size_t s = 0; s < ex.size(); ++s) {
      const V v = gamma ? u[D2] : l[s];
      for (const Nonzero& e : ex[s]) A(e.a, e.c) = A(e.a, e.c) + v * splat(e.g);
    }
  }

};

}  // namespace fdtune::sdp::detail::batch
