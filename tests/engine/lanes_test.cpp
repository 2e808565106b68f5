// The solver's batched lane kernels (engine/src/sdp/frequency_batch.h) against Eigen, lane by
// lane: the Jacobi eigenvalue range of the warm start, and the Cholesky-based inverse it uses.
#include "sdp/frequency_batch.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include <algorithm>
#include <complex>
#include <cstdio>
#include <random>
#include <vector>

namespace {

namespace batch = fdtune::sdp::detail::batch;
namespace lanes = fdtune::sdp::detail::lanes;
using cd = std::complex<double>;
constexpr int kLanes = lanes::kLanes;

/// Hermitian test matrices of size n, one per lane: random (several scales), diagonal, a
/// multiple of the identity, nearly singular, indefinite with a spread of 1e8, and a 2 x 2
/// coupling only (most off-diagonal entries exactly zero).
std::vector<Eigen::MatrixXcd> test_matrices(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0.0, 1.0);
  auto random = [&](double scale) {
    Eigen::MatrixXcd a(n, n);
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) a(i, j) = cd(g(rng), g(rng));
    return Eigen::MatrixXcd(scale * (a + a.adjoint()));
  };
  std::vector<Eigen::MatrixXcd> m;
  m.push_back(random(1.0));
  m.push_back(random(1e-6));
  Eigen::MatrixXcd d = Eigen::MatrixXcd::Zero(n, n);
  for (int i = 0; i < n; ++i) d(i, i) = cd(i - 1.5, 0);
  m.push_back(d);
  m.push_back(Eigen::MatrixXcd::Identity(n, n) * 3.0);
  const Eigen::MatrixXcd b = random(1.0).leftCols(1);
  m.push_back(b * b.adjoint() + 1e-12 * Eigen::MatrixXcd::Identity(n, n));  // rank one + tiny
  Eigen::MatrixXcd w = random(1.0);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXcd> es(w);
  Eigen::VectorXd spread(n);
  for (int i = 0; i < n; ++i) spread(i) = (i % 2 ? -1.0 : 1.0) * std::pow(10.0, 8.0 * i / std::max(1, n - 1));
  m.push_back(es.eigenvectors() * spread.cast<cd>().asDiagonal() * es.eigenvectors().adjoint());
  Eigen::MatrixXcd c = Eigen::MatrixXcd::Identity(n, n);
  c(1, 0) = cd(0.3, -0.4);
  c(0, 1) = std::conj(c(1, 0));
  m.push_back(c);
  m.push_back(random(1e4));
  return m;
}

template <int N>
lanes::CMat<N, N> to_lanes(const std::vector<Eigen::MatrixXcd>& m) {
  lanes::CMat<N, N> a;
  for (int j = 0; j < N; ++j)
    for (int i = 0; i < N; ++i)
      for (int l = 0; l < kLanes; ++l) {
        a(i, j).re[l] = m[static_cast<size_t>(l)](i, j).real();
        a(i, j).im[l] = m[static_cast<size_t>(l)](i, j).imag();
      }
  return a;
}

template <int N>
void check_eigenvalue_range(unsigned seed) {
  const std::vector<Eigen::MatrixXcd> m = test_matrices(N, seed);
  ASSERT_EQ(static_cast<int>(m.size()), kLanes);
  lanes::V lmin, amax;
  batch::eigenvalue_range(to_lanes<N>(m), lmin, amax);
  for (int l = 0; l < kLanes; ++l) {
    const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXcd>(m[static_cast<size_t>(l)], Eigen::EigenvaluesOnly).eigenvalues();
    const double ref_min = ev.minCoeff(), ref_amax = ev.cwiseAbs().maxCoeff();
    const double tol = 1e-13 * std::max(1e-300, m[static_cast<size_t>(l)].norm());
    EXPECT_NEAR(lmin[l], ref_min, tol) << "N " << N << " lane " << l << ": Jacobi " << lmin[l] << ", Eigen " << ref_min;
    EXPECT_NEAR(amax[l], ref_amax, tol) << "N " << N << " lane " << l << ": Jacobi " << amax[l] << ", Eigen " << ref_amax;
  }
}

TEST(LaneKernels, JacobiEigenvalueRangeMatchesEigen) {
  for (unsigned seed : {1u, 2u, 3u}) {
    check_eigenvalue_range<2>(seed);
    check_eigenvalue_range<3>(seed);
    check_eigenvalue_range<4>(seed);
    check_eigenvalue_range<6>(seed);
  }
}

TEST(LaneKernels, CholeskyInverseTimesMatrixIsIdentity) {
  constexpr int N = 6;
  std::vector<Eigen::MatrixXcd> m = test_matrices(N, 7);
  for (Eigen::MatrixXcd& a : m) {  // made definite as the warm start does: floor 1e-3 (1 + max |λ|)
    const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXcd>(a, Eigen::EigenvaluesOnly).eigenvalues();
    const double floor = 1e-3 * (1 + ev.cwiseAbs().maxCoeff());
    if (ev.minCoeff() < floor) a += (floor - ev.minCoeff()) * Eigen::MatrixXcd::Identity(N, N);
  }
  const lanes::CMat<N, N> A = to_lanes<N>(m);
  lanes::CMat<N, N> X, Si;
  bool ok[kLanes];
  std::fill(ok, ok + kLanes, true);
  batch::cholesky_inverse(A, X, ok);
  batch::gram_lower(X, Si);
  for (int l = 0; l < kLanes; ++l) {
    ASSERT_TRUE(ok[l]) << "lane " << l;
    Eigen::MatrixXcd inv(N, N);
    for (int j = 0; j < N; ++j)
      for (int i = 0; i < N; ++i) inv(i, j) = cd(Si(i, j).re[l], Si(i, j).im[l]);
    const Eigen::MatrixXcd& a = m[static_cast<size_t>(l)];
    const double cond = a.norm() * inv.norm();
    const double err = (a * inv - Eigen::MatrixXcd::Identity(N, N)).norm();
    EXPECT_LE(err, 1e-13 * cond) << "lane " << l << ": |A A^-1 - I| = " << err << ", cond " << cond;
  }
}

}  // namespace
