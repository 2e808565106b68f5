#pragma once
// Internal: one frequency-sampled LMI block of the structured mode (the block-by-block reference
// path; the batched kernels of frequency_kernels.h run the same formulas on lanes). See
// docs/SOLVER.md.

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/types.h"
#include "frequency_batch.h"
#include "ipm_core.h"

#include <Eigen/Dense>

#include <memory>
#include <type_traits>

namespace fdtune::sdp::detail {

/// F = F0 + T11 + [0 | K U] + [0 | K U]^H. Group coordinates u = [vec Re U; vec Im U] (+ γ).
/// Extra directions (top-left nz×nz Hermitian): the local Γ basis, or γ I as a coordinate.
/// The block-by-block reference path of the structured mode (the batched kernels run the same
/// formulas on lanes).
class FrequencyBlock final : public Block<cd> {
 public:
  /// The extra directions of a block's top-left nz×nz corner as their few nonzeros: the Hermitian
  /// basis of Γ (H2: diagonal, real and imaginary off-diagonal pairs), γ I (H∞ with γ), or none.
  /// The same for every block of a kind and size, so built once per problem and shared.
  static std::unique_ptr<const batch::Extras> make_extras(LmiKind kind, int nz, bool gamma);
  /// extras: make_extras(b.kind, b.nz, gamma); f0: room for the n × n constant term (column-major).
  /// The block refers to b's K and to extras, which must outlive it (the problem and Built do).
  FrequencyBlock(const LmiBlock& b, int r, int q, bool gamma, int gamma_coord, const batch::Extras& extras, cd* f0);
  int size() const override { return n_; }
  int num_local() const override { return nl_; }
  int rows() const { return r_; }
  int cols() const { return q_; }
  bool gamma() const { return gamma_; }
  const cd* K_data() const { return K_; }
  const cd* F0_data() const { return F0_; }
  const batch::Extras& extras_list() const { return nonzeros_; }
  const Eigen::VectorXd& local_cost() const override { return cost_; }

  void value(const Eigen::VectorXd& u, const Eigen::VectorXd& l, Eigen::MatrixXcd& F) const override;
  void apply(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const override;
  void adjoint(const Eigen::MatrixXcd& W, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const override;
  void schur(const Eigen::MatrixXcd& Sinv, const Eigen::MatrixXcd& Z, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
             Eigen::MatrixXd& Hll) const override;

 private:
  template <int A, int B>
  using CM = Eigen::Matrix<cd, A, B>;
  /// Calls fn with the block's (n, r, q) as compile-time constants for the common shapes
  /// (3×3 plant: 6, 6, 3; SISO: 2, 2, 1; SISO with 2 or 3 performance outputs), else Dynamic.
  template <typename Fn>
  void with_dims(Fn&& fn) const {
    using std::integral_constant;
    constexpr int D = Eigen::Dynamic;
    if (n_ == 6 && r_ == 6 && q_ == 3) return fn(integral_constant<int, 6>{}, integral_constant<int, 6>{}, integral_constant<int, 3>{});
    if (n_ == 2 && r_ == 2 && q_ == 1) return fn(integral_constant<int, 2>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{});
    if (n_ == 3 && r_ == 2 && q_ == 1) return fn(integral_constant<int, 3>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{});
    if (n_ == 4 && r_ == 2 && q_ == 1) return fn(integral_constant<int, 4>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{});
    fn(integral_constant<int, D>{}, integral_constant<int, D>{}, integral_constant<int, D>{});
  }
  // Fixed-size copies: Eigen's products of fixed-size Maps run ~8x slower than of owned ones.
  template <int N, int R>
  auto Kmap() const {
    if constexpr (N == Eigen::Dynamic) {
      return Eigen::Map<const CM<N, R>>(K_, n_, r_);
    } else {
      return CM<N, R>(Eigen::Map<const CM<N, R>>(K_, n_, r_));
    }
  }
  template <int N>
  static auto sq(const Eigen::MatrixXcd& a) {
    if constexpr (N == Eigen::Dynamic) {
      return Eigen::Map<const CM<N, N>>(a.data(), a.rows(), a.cols());
    } else {
      return CM<N, N>(Eigen::Map<const CM<N, N>>(a.data(), a.rows(), a.cols()));
    }
  }

  template <int N, int R, int Q>
  void apply_t(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const;
  template <int N, int R, int Q>
  void adjoint_t(const Eigen::MatrixXcd& Wd, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const;
  template <int N, int R, int Q>
  void schur_t(const Eigen::MatrixXcd& Sinvd, const Eigen::MatrixXcd& Zd, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
               Eigen::MatrixXd& Hll) const;

  int extras() const { return static_cast<int>(nonzeros_.size()); }
  double extra_value(int s, const Eigen::VectorXd& u, const Eigen::VectorXd& l) const {
    return gamma_ ? u(gcoord_) : l(s);
  }
  int nz_, q_, r_, n_;
  int nl_ = 0;
  const cd* K_;  ///< n × r, column-major (the LmiBlock's)
  const cd* F0_;  ///< n × n, column-major (Built::f0)
  bool gamma_;
  int gcoord_;
  using Nonzero = batch::Nonzero;
  const batch::Extras& nonzeros_;  ///< per extra direction: entries (row a, col c, value g)
  Eigen::VectorXd cost_;
};

}  // namespace fdtune::sdp::detail
