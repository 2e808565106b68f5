#pragma once
// Internal: the structured mode's coordinate maps — FrequencyMap (controller parameters θ to the
// samples' coordinates u_k, its adjoint and the Newton matrix's assembly Σ P_k^T H_k P_k by
// moments) and NullSpaceMap (the equalities eliminated: θ = θ_p + N z). See docs/SOLVER.md.

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "frequency_batch.h"
#include "ipm_core.h"
#include "lanes.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cstddef>
#include <cstring>
#include <functional>
#include <vector>

namespace fdtune::sdp::detail {

/// θ ↦ u_k = [vec Re U_k; vec Im U_k] (+ γ) with U_k[:, b] = Θ_b a_kb, a_kb = lift_b β_kb.
class FrequencyMap final : public CoordinateMap {
 public:
  explicit FrequencyMap(const FrequencyLmiProblem& p);
  int num_shared() const override { return ntheta_; }
  int num_groups() const override { return ngroups_; }
  int group_dim(int) const override { return gdim_; }
  int gamma_coord() const { return 2 * r_ * q_; }

  // forward and adjoint use a_kb = lift_{p,b} β_kb: Θ_b a_kb = (Θ_b lift_{p,b}) β_kb, with the
  // small r × e products T_pb = Θ_b lift_{p,b} formed once per call, and the basis values β_kb
  // of a class of points (the same for all of them) read once per chunk of frequencies for all
  // its points, 8 frequencies at a time in SIMD lanes (the groups' vectors go in and out by 8 × 8
  // transposes), rather than streaming the K_p × d_b values a_kb of every point (4.7 MB at the
  // paper's size) in every call through Eigen GEMMs of 6-row operands.
  void forward(const Eigen::VectorXd& x, bool, std::vector<Eigen::VectorXd>& u, int threads) const override;
  /// forward in two steps, so that a pass that works on lanes (the fused Newton assembly's
  /// residual, the back substitutions) can form the batches' u itself: tt = T_pb per point and
  /// column (r × e each, at point pi's tsize_ doubles), then the lanes' u at frequencies k0 … k0 + 7
  /// of point pi (out: rows i + r b, rq + i + r b; lanes past the point's last frequency repeat it).
  void lift_params(const Eigen::VectorXd& x, std::vector<double>& tt) const;
  void forward_point(int pi, int k0, const std::vector<double>& tt, lanes::V* out) const {
    using lanes::V;
    const BasisValues& bv = basis_[point_class_[static_cast<size_t>(pi)]];
    const int rq = r_ * q_;
    for (int b = 0; b < q_; ++b) {
      const double* t = tt.data() + pi * tsize_ + toff_[b];
      V* ore = out + r_ * b;
      V* oim = out + rq + r_ * b;
      for (int i = 0; i < r_; ++i) ore[i] = oim[i] = V{};
      for (int e = 0; e < bv.re[b].cols(); ++e) {
        const V br = bv.lanes(bv.re[b], k0, e), bi = bv.lanes(bv.im[b], k0, e);
        for (int i = 0; i < r_; ++i) {
          const V ti = lanes::splat(t[e * r_ + i]);
          ore[i] += ti * br;
          oim[i] += ti * bi;
        }
      }
    }
  }
  void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const override;
  /// The adjoint of the groups' parts that src(pi, k0, gv) forms in lanes (gdim_ rows; adjoint
  /// gathers them from the groups' vectors, the corrector's right-hand side forms them from the
  /// lanes the predictor kept).
  void adjoint_lanes(const std::function<void(int, int, lanes::V*)>& src, Eigen::VectorXd& g, int threads) const;
  // The adjoint in three steps, so that a pass that forms the groups' parts in lanes (the fused
  // Newton assembly's residual) can feed it without writing them out: per chunk c and point of
  // its class, adjoint_batch accumulates the batch at frequencies [k0, k0 + count) (gv: the lanes'
  // group parts, rows i + r b and rq + i + r b) into acc (tsize_ lanes: G_pb per column b), in
  // ascending k0; adjoint_partial sums acc's lanes into the chunk's partial (partial_offset);
  // adjoint_finish adds the partials over the chunks in order and applies the lifts.
  size_t partials_size() const { return chunks_.size() * p_.points.size() * static_cast<size_t>(tsize_); }
  size_t partial_offset(int c, int pi) const {
    return (static_cast<size_t>(c) * p_.points.size() + static_cast<size_t>(pi)) * static_cast<size_t>(tsize_);
  }
  int partial_lanes() const { return tsize_; }
  void adjoint_batch(int c, int k0, int count, const lanes::V* gv, lanes::V* acc) const {
    using lanes::V;
    const BasisValues& bv = basis_[chunks_[c].cls];
    const int rq = r_ * q_;
    V mask;
    for (int l = 0; l < lanes::kLanes; ++l) mask[l] = l < count ? 1.0 : 0.0;  // (lanes past count: padding)
    for (int b = 0; b < q_; ++b) {
      V* t = acc + toff_[b];
      for (int i0 = 0; i0 < r_; i0 += kMaxR) {  // (rows in blocks of kMaxR: the masked parts on the stack)
        const int ni = std::min(kMaxR, r_ - i0);
        V gre[kMaxR], gim[kMaxR];
        for (int i = 0; i < ni; ++i) {
          gre[i] = gv[r_ * b + i0 + i] * mask;
          gim[i] = gv[rq + r_ * b + i0 + i] * mask;
        }
        for (int e = 0; e < bv.re[b].cols(); ++e) {
          const V br = bv.lanes(bv.re[b], k0, e), bi = bv.lanes(bv.im[b], k0, e);
          for (int i = 0; i < ni; ++i) t[e * r_ + i0 + i] += br * gre[i] + bi * gim[i];
        }
      }
    }
  }
  void adjoint_partial(const lanes::V* acc, double* gp) const {
    for (int j = 0; j < tsize_; ++j) {
      double sum = 0;
      for (int l = 0; l < lanes::kLanes; ++l) sum += acc[j][l];
      gp[j] = sum;
    }
  }
  void adjoint_finish(const std::vector<double>& gt, Eigen::VectorXd& g) const;
  void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const override;

  /// Work chunks of the Newton assembly: (class of points sharing basis values, frequencies
  /// [k0, k1)); the class's points and their moment weights (points × distinct weights).
  int num_chunks() const { return static_cast<int>(chunks_.size()); }
  int chunk_k0(int c) const { return chunks_[c].k0; }
  int chunk_k1(int c) const { return chunks_[c].k1; }
  const std::vector<int>& chunk_points(int c) const { return units_[classes_[chunks_[c].cls].first].points; }
  const Eigen::MatrixXd& chunk_weights(int c) const { return classes_[chunks_[c].cls].weights; }
  int first_group(int point) const { return first_[point]; }
  bool has_gamma() const { return gamma_; }

  /// Frequency k of chunk c: the units' moment columns from the weighted sums
  /// get(d, row, col) = Σ_p w_d(p) H_pk(row, col) of the class's points.
  template <typename Get>
  void store_moments(int c, int k, Get&& get) const {
    const int rq = r_ * q_;
    const ClassUnits& cl = classes_[chunks_[c].cls];
    for (int ui = 0; ui < cl.count; ++ui) {
      const Unit& un = units_[cl.first + ui];
      for (size_t mn = 0; mn < un.Hm.size(); ++mn) {
        if (un.same_as[mn] != static_cast<int>(mn)) continue;
        const int d = un.weight_col[mn];
        for (int ss = 0; ss < 4; ++ss) {
          const int s = ss / 2, s2 = ss % 2;
          double* out = un.Hm[mn].col(4 * k + ss).data();
          for (int i2 = 0; i2 < r_; ++i2)
            for (int i = 0; i < r_; ++i) out[i + r_ * i2] = get(d, s * rq + r_ * un.b + i, s2 * rq + i2 + r_ * un.b2);
        }
      }
    }
  }

  /// The same from full column-major ld × ld sums A_d at a + d ld² (contiguous copies).
  void store_moments(int c, int k, const double* a, int ld) const;

  /// H from the units' moment sums (store_moments for every chunk and frequency); Hu is needed
  /// only for the γ row of min-γ problems.
  void hessian_from_moments(const std::vector<Eigen::MatrixXd>* Hu, Eigen::MatrixXd& H, int threads) const;


 private:
  /// Hessian work unit: a column pair (b ≤ b2) over points that share their basis values.
  /// Their lifts are expanded as lift_{p,b} = Σ_m w_pm Λ_m (rank of the lifts, 2 for affine
  /// LPV), so Σ_p lift_p C_p lift_p'^T needs one GEMM per moment pair (m, n) instead of one per
  /// point: C_mn = (Σ_p w_pm w'_pn Hm_p)^T Gm, Gm = the basis products (constant).
  struct Unit {
    int b = 0, b2 = 0;
    std::vector<int> points;
    Eigen::MatrixXd Gm;                     ///< 4K × e1 e2: s(β_kb[c]) s'(β_kb2[c']) (only when b1s is empty)
    /// The same factors for moment_product (when e1, e2 ≤ 8; else empty): b1s[(2k + s) e1 + c] =
    /// s(β_kb[c]), b2v[2k + s'] = s'(β_kb2[·]) in lanes (zero past e2).
    int e1 = 0, e2 = 0;
    std::vector<double> b1s;
    std::vector<lanes::V> b2v;
    std::vector<Eigen::MatrixXd> Lam1, Lam2;  ///< d × e lift basis of column b, b2
    std::vector<int> weight_col;            ///< per moment pair (m, n): its column w_pm w'_pn in the class's weights
    /// Per moment pair: the first pair with the same weight column (its Hm and C are equal: the
    /// pair (1, 0) repeats (0, 1) when b and b2 share their lift), the pair itself otherwise;
    /// only those pairs are stored and multiplied.
    std::vector<int> same_as;
    mutable std::vector<Eigen::MatrixXd> Hm, C;  ///< Hm: r² × 4K moment sums (transposed)
    mutable Eigen::MatrixXd D;                 ///< d1 × (d2 r²): the unit's Hessian blocks, per (i, i2)
  };
  /// C = Hm Gm (r² × e1 e2) for a unit, with Gm's rows s(β_kb[c]) s'(β_kb2[c']) used as the
  /// Khatri-Rao product they are: per frequency k and part s, T = Σ_s' Hm(·, 4k+2s+s') β'_s'(k, ·)
  /// (a lane per c', e2 ≤ 8), then C(·, c, ·) += β_s(k, c) T: 35 % fewer multiply-adds than the
  /// GEMM, and register tiles (Eigen's GEMM, blocked for large operands, runs these thin
  /// 36 × 2000 × 49 shapes far below the machine's peak). Other sizes use the GEMM.
  void moment_product(const Unit& un, const Eigen::MatrixXd& Hm, Eigen::MatrixXd& C) const;
  template <int TI, int E1>
  static void moment_tile(const double* hm, int rr, int i0, int k0, int k1, const double* b1s, const lanes::V* b2v,
                          lanes::V* acc);
  template <typename Fn>
  static void dispatch_e1(int e1, Fn&& fn) {
    switch (e1) {
      case 1: fn(std::integral_constant<int, 1>{}); return;
      case 2: fn(std::integral_constant<int, 2>{}); return;
      case 3: fn(std::integral_constant<int, 3>{}); return;
      case 4: fn(std::integral_constant<int, 4>{}); return;
      case 5: fn(std::integral_constant<int, 5>{}); return;
      case 6: fn(std::integral_constant<int, 6>{}); return;
      case 7: fn(std::integral_constant<int, 7>{}); return;
      default: fn(std::integral_constant<int, 8>{}); return;
    }
  }
  /// Lift basis of column b over the points: vec(lift_{p,b}) = Σ_m vec(Λ_m) w(p, m).
  void lift_basis(const std::vector<int>& pts, int b, std::vector<Eigen::MatrixXd>& Lam, Eigen::MatrixXd& w) const;
  void build_units();
  /// The units of one class of points (consecutive in units_), and fixed frequency chunks of it.
  struct ClassUnits {
    int first = 0, count = 0;
    Eigen::MatrixXd weights;  ///< points × distinct coefficient columns of the units
  };
  struct Chunk {
    int cls = 0, k0 = 0, k1 = 0;
  };
  std::vector<ClassUnits> classes_;
  std::vector<Chunk> chunks_;
  const FrequencyLmiProblem& p_;
  int r_ = 0, q_ = 0, ntheta_ = 0, gdim_ = 0, ngroups_ = 0;
  bool gamma_ = false;
  std::vector<int> off_, first_;
  /// A class's basis values: per column b, Re and Im of β_kb (K × e_b, row k), padded to a
  /// multiple of kLanes rows by repeating the last.
  struct BasisValues {
    std::vector<Eigen::MatrixXd> re, im;
    /// Lanes l: entry (k0 + l, e) of m.
    static lanes::V lanes(const Eigen::MatrixXd& m, int k0, int e) {
      lanes::V v;
      std::memcpy(&v, m.data() + k0 + m.rows() * e, sizeof v);
      return v;
    }
  };
  std::vector<BasisValues> basis_;  ///< per class
  std::vector<int> point_class_;    ///< per point: its class
  static constexpr int kMaxR = 16;  ///< adjoint_batch's row block
  std::vector<int> toff_;           ///< per column: T_pb's offset in a point's tsize_ doubles (r × the largest e_b)
  int tsize_ = 0;
  std::vector<Unit> units_;
};

/// z ↦ θ = θ_p + N z, then the inner map.
class NullSpaceMap final : public CoordinateMap {
 public:
  NullSpaceMap(const CoordinateMap& inner, Eigen::MatrixXd N, Eigen::VectorXd xp);
  int num_shared() const override { return static_cast<int>(N_.cols()); }
  int num_groups() const override { return in_.num_groups(); }
  int group_dim(int g) const override { return in_.group_dim(g); }
  void forward(const Eigen::VectorXd& z, bool with_offset, std::vector<Eigen::VectorXd>& u,
               int threads) const override;
  /// x = N z (+ x_p): the inner map's parameters.
  void shared_forward(const Eigen::VectorXd& z, bool with_offset, Eigen::VectorXd& x) const {
    x = N_ * z;
    if (with_offset) x += xp_;
  }
  void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const override;
  /// g = N^T gx (the inner map's adjoint gx to the null-space coordinates).
  void shared_adjoint(const Eigen::VectorXd& gx, Eigen::VectorXd& g) const { g = N_.transpose() * gx; }
  void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const override;
  /// H = N^T Hx N: the inner map's Hessian in the null-space coordinates. N's unit columns select
  /// rows and columns of Hx; only its other columns (Nd_, on the rows they touch) enter products:
  /// at the paper's size 126 of 234 rows and 108 of 216 columns, 6.1 instead of 22.7 M
  /// multiply-adds. Both by fixed column blocks in parallel: the same
  /// sums for any thread count.
  void reduce(const Eigen::MatrixXd& Hx, Eigen::MatrixXd& H, int threads) const;

 private:
  const CoordinateMap& in_;
  Eigen::MatrixXd N_;
  Eigen::VectorXd xp_;
  std::vector<int> unit_cols_, unit_rows_;  ///< N's columns e_i (column, i)
  std::vector<int> dense_cols_, dense_rows_;  ///< N's other columns, and the rows where they are nonzero
  Eigen::MatrixXd Nd_;                      ///< N(dense_rows_, dense_cols_)
};

}  // namespace fdtune::sdp::detail
