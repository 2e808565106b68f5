#pragma once
// Internal: SIMD lanes for batched per-block work. One lane per block of a batch; a complex
// number is a pair of lanes (structure of arrays), so a complex multiply-add is four lane FMAs
// with no shuffles. GCC vector extensions: AVX-512 at the x86-64-v4 level (isa.h) or with
// -march=native, split into narrower instructions otherwise (the same formulas, lane by lane).

// -Wpsabi notes that 64-byte vector arguments change the ABI without AVX-512: these helpers are
// inline and internal to the solver, so the ABI note does not apply (left ignored for includers).
#pragma GCC diagnostic ignored "-Wpsabi"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace fdtune::sdp::detail::lanes {

constexpr int kLanes = 8;
typedef double V __attribute__((vector_size(kLanes * sizeof(double))));

/// s in every lane (a broadcast: `V{} + s` compiled to an add of zero before each broadcast).
inline V splat(double s) {
  static_assert(kLanes == 8);
  return V{s, s, s, s, s, s, s, s};
}

/// dst = v without reading dst's cache line first (a non-temporal store; for records the pass
/// writes and does not read again: the next read is a later pass's). Call fence() before the
/// records are handed to another thread.
inline void stream(V& dst, const V& v) {
#if defined(__AVX512F__)
  _mm512_stream_pd(reinterpret_cast<double*>(&dst), static_cast<__m512d>(v));
#else
  dst = v;
#endif
}
inline void stream_n(V* dst, const V* src, int n) {
  for (int i = 0; i < n; ++i) stream(dst[i], src[i]);
}
inline void fence() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_sfence();
#endif
}

/// A complex number per lane.
struct C {
  V re, im;
};
inline C operator+(const C& a, const C& b) { return {a.re + b.re, a.im + b.im}; }
inline C operator-(const C& a, const C& b) { return {a.re - b.re, a.im - b.im}; }
inline C operator*(const C& a, const C& b) { return {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re}; }
inline C operator*(const V& s, const C& a) { return {s * a.re, s * a.im}; }
inline C conj(const C& a) { return {a.re, -a.im}; }
/// acc += a b
inline void fma(C& acc, const C& a, const C& b) {
  acc.re += a.re * b.re - a.im * b.im;
  acc.im += a.re * b.im + a.im * b.re;
}
/// acc += conj(a) b
inline void fma_ca(C& acc, const C& a, const C& b) {
  acc.re += a.re * b.re + a.im * b.im;
  acc.im += a.re * b.im - a.im * b.re;
}
inline C zero() { return {V{}, V{}}; }

/// Column-major R×Cc complex matrix per lane.
template <int R, int Cc>
struct CMat {
  C a[R * Cc];
  C& operator()(int i, int j) { return a[i + R * j]; }
  const C& operator()(int i, int j) const { return a[i + R * j]; }
  void set_zero() {
    for (C& c : a) c = zero();
  }
};
/// Hermitian N×N matrix per lane, packed: the real diagonal and the strictly lower triangle
/// (column by column), half the bytes of a CMat.
template <int N>
struct HMat {
  V d[N];
  C o[N * (N - 1) / 2];
};
/// Column-major R×Cc real matrix per lane.
template <int R, int Cc>
struct RMat {
  V a[R * Cc];
  V& operator()(int i, int j) { return a[i + R * j]; }
  const V& operator()(int i, int j) const { return a[i + R * j]; }
  void set_zero() {
    for (V& c : a) c = V{};
  }
};

}  // namespace fdtune::sdp::detail::lanes
