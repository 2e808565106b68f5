// Structured mode: frequency-sampled LMIs with the Newton system in the shared parameters.
#include "fdtune/engine/sdp/frequency_lmi.h"

#include "fdtune/engine/types.h"
#include "frequency_batch.h"
#include "ipm_core.h"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <exception>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace fdtune::sdp {
namespace {

using cd = std::complex<double>;
using detail::Block;
using detail::CoordinateMap;
namespace batch = detail::batch;
namespace lanes = detail::lanes;

// ---------------------------------------------------------------------------------------------
/// F = F0 + T11 + [0 | K U] + [0 | K U]^H. Group coordinates u = [vec Re U; vec Im U] (+ γ).
/// Extra directions (top-left nz×nz Hermitian): the local Γ basis, or γ I as a coordinate.
class FrequencyBlock final : public Block<cd> {
 public:
  /// The extra directions of a block's top-left nz×nz corner as their few nonzeros: the Hermitian
  /// basis of Γ (H2: diagonal, real and imaginary off-diagonal pairs), γ I (H∞ with γ), or none.
  /// The same for every block of a kind and size, so built once per problem and shared.
  static std::unique_ptr<const batch::Extras> make_extras(LmiKind kind, int nz, bool gamma) {
    auto ex = std::make_unique<batch::Extras>();
    if (kind == LmiKind::H2) {
      for (int a = 0; a < nz; ++a) ex->push_back({{a, a, cd(1)}});
      for (int a = 0; a < nz; ++a)
        for (int c = a + 1; c < nz; ++c) ex->push_back({{c, a, cd(1)}, {a, c, cd(1)}});
      for (int a = 0; a < nz; ++a)
        for (int c = a + 1; c < nz; ++c) ex->push_back({{c, a, cd(0, -1)}, {a, c, cd(0, 1)}});
    } else if (gamma) {
      std::vector<Nonzero> diag;
      for (int a = 0; a < nz; ++a) diag.push_back({a, a, cd(1)});
      ex->push_back(diag);
    }
    return ex;
  }
  /// extras: make_extras(b.kind, b.nz, gamma); f0: room for the n × n constant term (column-major).
  /// The block refers to b's K and to extras, which must outlive it (the problem and Built do).
  FrequencyBlock(const LmiBlock& b, int r, int q, bool gamma, int gamma_coord, const batch::Extras& extras, cd* f0)
      : nz_(b.nz), q_(q), r_(r), n_(b.nz + q), K_(b.K.data()), F0_(f0), gamma_(gamma), gcoord_(gamma_coord),
        nonzeros_(extras) {
    Eigen::Map<Eigen::MatrixXcd> F0(f0, n_, n_);
    F0 = b.F0;
    if (b.kind == LmiKind::H2) {
      nl_ = nz_ * nz_;
      cost_ = Eigen::VectorXd::Zero(nl_);
      cost_.head(nz_).setConstant(b.weight);
    } else if (!gamma_) {
      F0.topLeftCorner(nz_, nz_) += Eigen::MatrixXcd::Identity(nz_, nz_);
    }
  }
  int size() const override { return n_; }
  int num_local() const override { return nl_; }
  int rows() const { return r_; }
  int cols() const { return q_; }
  bool gamma() const { return gamma_; }
  const cd* K_data() const { return K_; }
  const cd* F0_data() const { return F0_; }
  const batch::Extras& extras_list() const { return nonzeros_; }
  const Eigen::VectorXd& local_cost() const override { return cost_; }

  void value(const Eigen::VectorXd& u, const Eigen::VectorXd& l, Eigen::MatrixXcd& F) const override {
    apply(u, l, F);
    F += Eigen::Map<const Eigen::MatrixXcd>(F0_, n_, n_);
  }
  void apply(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const override {
    with_dims([&](auto n, auto r, auto q) { apply_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(du, dl, dF); });
  }
  void adjoint(const Eigen::MatrixXcd& W, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const override {
    with_dims([&](auto n, auto r, auto q) { adjoint_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(W, gu, gl); });
  }
  void schur(const Eigen::MatrixXcd& Sinv, const Eigen::MatrixXcd& Z, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
             Eigen::MatrixXd& Hll) const override {
    with_dims([&](auto n, auto r, auto q) { schur_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(Sinv, Z, Huu, Hul, Hll); });
  }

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
  void apply_t(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXcd& dF) const {
    CM<R, Q> U(r_, q_);
    const int rq = r_ * q_;
    for (int b = 0; b < q_; ++b)
      for (int i = 0; i < r_; ++i) U(i, b) = cd(du(i + r_ * b), du(rq + i + r_ * b));
    const CM<N, Q> L = Kmap<N, R>() * U;  // n × q
    CM<N, N> F = CM<N, N>::Zero(n_, n_);
    F.template rightCols<Q>(q_) = L;
    F.template bottomRows<Q>(q_) += L.adjoint();
    for (int s = 0; s < extras(); ++s) {
      const double v = extra_value(s, du, dl);
      for (const Nonzero& e : nonzeros_[s]) F(e.a, e.c) += v * e.g;
    }
    dF.resize(n_, n_);
    Eigen::Map<CM<N, N>>(dF.data(), n_, n_) = F;
  }
  template <int N, int R, int Q>
  void adjoint_t(const Eigen::MatrixXcd& Wd, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const {
    // Re tr(E W) only sees the Hermitian part of W: bottom rows and the top-left block of it.
    const auto W = sq<N>(Wd);
    CM<Q, N> Wq = W.template bottomRows<Q>(q_);
    Wq += W.template rightCols<Q>(q_).adjoint();
    const CM<Q, R> Mq = Wq * Kmap<N, R>();  // q × r, twice the Hermitian part's
    const int rq = r_ * q_;
    for (int b = 0; b < q_; ++b)
      for (int i = 0; i < r_; ++i) {
        gu(i + r_ * b) += Mq(b, i).real();
        gu(rq + i + r_ * b) -= Mq(b, i).imag();
      }
    gl.resize(nl_);
    for (int s = 0; s < extras(); ++s) {
      cd acc = 0;  // Σ G(a,c) Wh(c,a), Wh = (W + W^H)/2
      for (const Nonzero& e : nonzeros_[s]) acc += e.g * 0.5 * (W(e.c, e.a) + std::conj(W(e.a, e.c)));
      if (gamma_) {
        gu(gcoord_) += acc.real();
      } else {
        gl(s) = acc.real();
      }
    }
  }
  template <int N, int R, int Q>
  void schur_t(const Eigen::MatrixXcd& Sinvd, const Eigen::MatrixXcd& Zd, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
               Eigen::MatrixXd& Hll) const {
    constexpr int NZ = (N == Eigen::Dynamic || Q == Eigen::Dynamic) ? Eigen::Dynamic : N - Q;
    const auto Sinv = sq<N>(Sinvd);
    const auto Z = sq<N>(Zd);
    const auto K = Kmap<N, R>();
    // TS = S^-1 K, TZ = Z K: their last q rows are P1 = E^T S^-1 K, P2 = E^T Z K (q × r), their
    // first nz rows the cross terms' (S^-1)_1: K and Z_1: K.
    const CM<N, R> TS = Sinv * K, TZ = Z * K;
    const CM<Q, R> P1 = TS.template bottomRows<Q>(q_);
    const CM<Q, R> P2 = TZ.template bottomRows<Q>(q_);
    const CM<Q, Q> R1 = Sinv.template bottomRightCorner<Q, Q>(q_, q_);
    const CM<Q, Q> R3 = Z.template bottomRightCorner<Q, Q>(q_, q_);
    const CM<R, R> R2 = K.adjoint() * TZ;  // r × r
    const CM<R, R> R4 = K.adjoint() * TS;
    // Complex coordinate t = (i, b) ↦ i + r b. With A(t,s) = P1(b,ii) P2(bb,i) + P1(bb,i) P2(b,ii)
    // (symmetric) and C(t,s) = R1(b,bb) R2(ii,i) + R3(b,bb) R4(ii,i) (Hermitian), the real
    // Hessian of (Re U, Im U) is [Re(A+C), -Im(A+C)^T; -Im(A+C), Re(C-A)] (blocks written per
    // column pair (b, bb) as outer products and scaled matrices).
    const int rq = r_ * q_;
    const CM<R, R> R2t = R2.transpose(), R4t = R4.transpose();
    for (int bb = 0; bb < q_; ++bb)
      for (int b = bb; b < q_; ++b) {
        const CM<R, R> Ab = P2.row(bb).transpose() * P1.row(b) + P1.row(bb).transpose() * P2.row(b);  // (i, ii)
        const CM<R, R> Cb = R1(b, bb) * R2t + R3(b, bb) * R4t;
        const CM<R, R> AC = Cb + Ab, CA = Cb - Ab;
        auto put = [&](int bt, int bs, const auto& ac, const auto& ca) {
          Huu.block(r_ * bt, r_ * bs, r_, r_) += ac.real();
          Huu.block(rq + r_ * bt, rq + r_ * bs, r_, r_) += ca.real();
          Huu.block(rq + r_ * bt, r_ * bs, r_, r_) -= ac.imag();
        };
        put(b, bb, AC, CA);
        if (b != bb) {  // A(s,t) = A(t,s), C(s,t) = conj C(t,s)
          const CM<R, R> At = Ab.transpose(), Ch = Cb.adjoint();
          put(bb, b, Ch + At, Ch - At);
        }
      }
    // Huu(Re_t, Im_s) = Huu(Im_s, Re_t).
    for (int j = 0; j < rq; ++j)  // disjoint blocks: no temporary
      for (int i = 0; i < rq; ++i) Huu(i, rq + j) = Huu(rq + j, i);
    const int ne = extras();
    if (ne == 0) {
      Hul.resize(Huu.rows(), 0);
      Hll.resize(0, 0);
      return;
    }
    // Cross terms with the top-left directions: Re tr(L_t V_s), V_s = S^-1 G_s Z + Z G_s S^-1.
    // Only rows nz.. of V_s matter; with G_s = Σ g e_a e_c^T (its few nonzeros),
    // V_s.bottomRows(q) K = Σ g (Sinv_21[:, a] (Z_1: K)[c, :] + Z_21[:, a] (Sinv_1: K)[c, :]).
    thread_local Eigen::MatrixXd cross, ee;
    cross.resize(2 * rq, ne);
    ee.resize(ne, ne);
    const CM<NZ, R> ZK = TZ.template topRows<NZ>(nz_);  // nz × r
    const CM<NZ, R> SK = TS.template topRows<NZ>(nz_);
    CM<Q, R> Mv(q_, r_);
    for (int s = 0; s < ne; ++s) {
      Mv.setZero();
      for (const Nonzero& nzv : nonzeros_[s]) {
        Mv.noalias() += nzv.g * (Sinv.template block<Q, 1>(nz_, nzv.a, q_, 1) * ZK.row(nzv.c));
        Mv.noalias() += nzv.g * (Z.template block<Q, 1>(nz_, nzv.a, q_, 1) * SK.row(nzv.c));
      }
      for (int b = 0; b < q_; ++b)
        for (int i = 0; i < r_; ++i) {
          cross(i + r_ * b, s) = Mv(b, i).real();
          cross(rq + i + r_ * b, s) = -Mv(b, i).imag();
        }
      // Re tr(G_s2 S11 G_s Z11) = Σ g2 g S11(c2, a) Z11(c, a2)
      for (int s2 = 0; s2 < ne; ++s2) {
        cd acc = 0;
        for (const Nonzero& x : nonzeros_[s])
          for (const Nonzero& y : nonzeros_[s2]) acc += y.g * x.g * Sinv(y.c, x.a) * Z(x.c, y.a);
        ee(s2, s) = acc.real();
      }
    }
    if (gamma_) {
      Huu.block(0, gcoord_, 2 * rq, 1) += cross;
      Huu.block(gcoord_, 0, 1, 2 * rq) += cross.transpose();
      Huu(gcoord_, gcoord_) += ee(0, 0);
      Hul.resize(Huu.rows(), 0);
      Hll.resize(0, 0);
    } else {
      Hul.setZero(Huu.rows(), ne);
      Hul.topRows(2 * rq) = cross;
      Hll.resize(ne, ne);
      for (int c = 0; c < ne; ++c)
        for (int a = 0; a < ne; ++a) Hll(a, c) = 0.5 * (ee(a, c) + ee(c, a));
    }
  }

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

// ---------------------------------------------------------------------------------------------
/// Batched kernels over kBatch consecutive samples whose blocks have the same structure (the
/// samples of one operating point): one SIMD lane per sample.
class FrequencyKernels final : public detail::BatchKernels<cd> {
 public:
  /// The groups of a batch's lanes (lanes ≥ count repeat the last group).
  struct LaneSet {
    int g[lanes::kLanes];
    int count;
  };
  static LaneSet consecutive(int g0, int count) {
    LaneSet ls{};
    for (int l = 0; l < lanes::kLanes; ++l) ls.g[l] = g0 + std::min(l, count - 1);
    ls.count = count;
    return ls;
  }
  /// The shape code of lane sets that can run as one batch shape (each set is one batch), 0 if
  /// none (see classify).
  int shape_of(const std::vector<LaneSet>& sets) const {
    std::vector<int> gs;
    for (const LaneSet& ls : sets) gs.insert(gs.end(), ls.g, ls.g + ls.count);
    return gs.empty() ? 0 : classify_groups(gs);
  }
  /// Fused Newton assembly over the samples of one frequency batch at several operating points:
  /// for each set i (a batch of groups, one lane per frequency) the group Schur matrices H_i
  /// (with the local elimination; each block's Hul, HllL kept as in schur), and their weighted
  /// sums A_d = Σ_i w(i, d) H_i lane by lane. Then out(l, get) for each lane l < count, with
  /// get(d, row, col) the lane's A_d(row, col). `code` = shape_of(sets) (nonzero). ok[j] = 0
  /// where H_ll is not positive definite. Also the predictor's first half (direction_rhs with
  /// predictor) into ws.rg and the blocks (each set must be consecutive groups). With norms: at
  /// S^-1 = Z = I without the elimination and without the predictor (BatchKernels::norms).
  /// Min-γ problems are not handled (their γ row is not in A_d).
  /// With residual: fwd(i, uv) forms set i's u lanes (instead of ws.u), and adj(i, gv, count) gets
  /// its 𝒜_u*(Z) lanes, adj(sets.size() + i, ...) its predictor lanes (instead of ws.gu, ws.rg).
  template <typename Out, typename Adj, typename Fwd>
  void weighted_schur(detail::Workspace<cd>& ws, int code, const std::vector<LaneSet>& sets, const Eigen::MatrixXd& w,
                      std::vector<char>& ok, bool norms, Out&& out, const detail::FusedResidual* residual, Adj&& adj,
                      Fwd&& fwd) const {
    dispatch_code(code, [&](auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      using S = batch::FrequencySchur<N, R, Q>;
      constexpr int D2 = S::D2;
      using Acc = typename S::Acc;
      // The sets' matrices are summed kSets at a time (each moment entry read and written once per
      // kSets sets, in the same order of additions): the moment sums' read-modify-writes of L2
      // were most of this pass's memory traffic.
      constexpr int kSets = 3;
      thread_local std::vector<std::unique_ptr<Acc>> accs, mom;
      while (static_cast<int>(accs.size()) < kSets) accs.push_back(std::make_unique<Acc>());
      const int nd = static_cast<int>(w.cols());
      while (static_cast<int>(mom.size()) < nd) mom.push_back(std::make_unique<Acc>());
      for (int d = 0; d < nd; ++d)
        for (int c = 0; c < D2; ++c)
          for (int rr = c; rr < D2; ++rr) (*mom[d])(rr, c) = V{};
      const size_t nsets = sets.size();
      for (size_t i0 = 0; i0 < nsets; i0 += kSets) {
        const int ns = static_cast<int>(std::min<size_t>(kSets, nsets - i0));
        for (int j = 0; j < ns; ++j) {
          const size_t i = i0 + static_cast<size_t>(j);
          Acc& acc = *accs[static_cast<size_t>(j)];
          if (residual) {  // (sets are whole batches of the store: stored_batch; never with norms)
            constexpr int G = batch::FrequencyDirection<N, R, Q>::G;
            V uv[G] = {}, guv[G], rgv[G];
            fwd(i, uv);
            thread_local std::vector<Hand<N>> hand;
            const size_t np = positions(batch_of_[sets[i].g[0]]);
            if (hand.size() < np) hand.resize(np);
            residual_t<N, R, Q>(ws, sets[i].g[0], sets[i].count, residual->step, *residual->ok, guv, uv, hand.data());
            adj(i, static_cast<const V*>(guv), sets[i].count);
            (*residual->done)[static_cast<size_t>(batch_of_[sets[i].g[0]])] = 1;
            schur_acc<N, R, Q>(ws, sets[i], ok, norms, acc, &ws.rg, rgv, hand.data());
            adj(i + nsets, static_cast<const V*>(rgv), sets[i].count);
          } else {
            schur_acc<N, R, Q>(ws, sets[i], ok, norms, acc, norms ? nullptr : &ws.rg);
          }
        }
        // (by entry, every moment: each acc is read once)
        constexpr int kMaxMoments = 4;
        for (int d0 = 0; d0 < nd; d0 += kMaxMoments) {
          const int nm = std::min(kMaxMoments, nd - d0);
          V wv[kSets][kMaxMoments];
          Acc* md[kMaxMoments];
          for (int d = 0; d < nm; ++d) {
            for (int j = 0; j < ns; ++j) wv[j][d] = lanes::splat(w(static_cast<Eigen::Index>(i0) + j, d0 + d));
            md[d] = mom[d0 + d].get();
          }
          const auto sum = [&](auto nsc) {
            constexpr int NS = decltype(nsc)::value;
            const Acc* ap[NS];
            for (int j = 0; j < NS; ++j) ap[j] = accs[static_cast<size_t>(j)].get();
            for (int c = 0; c < D2; ++c)
              for (int rr = c; rr < D2; ++rr) {
                V a[NS];
                for (int j = 0; j < NS; ++j) a[j] = (*ap[j])(rr, c);
                for (int d = 0; d < nm; ++d) {
                  V m = (*md[d])(rr, c);
                  for (int j = 0; j < NS; ++j) m += wv[j][d] * a[j];
                  (*md[d])(rr, c) = m;
                }
              }
          };
          static_assert(kSets == 3);
          if (ns == 3) sum(std::integral_constant<int, 3>{});
          else if (ns == 2) sum(std::integral_constant<int, 2>{});
          else sum(std::integral_constant<int, 1>{});
        }
      }
      for (int l = 0; l < sets[0].count; ++l)
        out(l, [&](int d, int row, int col) { return row >= col ? (*mom[d])(row, col)[l] : (*mom[d])(col, row)[l]; });
    });
  }
  /// What the batched kernels read of a batch position's blocks (the same in every group of a
  /// batched batch, classify), copied into one small array: reading it through the group's block
  /// list and the block object cost two cache misses per position and pass at the paper's size.
  struct Head {
    int nl = 0;
    bool gam = false;
    const batch::Extras* ex = nullptr;
    int num_local() const { return nl; }
    bool gamma() const { return gam; }
    const batch::Extras& extras_list() const { return *ex; }
  };
  const Head& head(int b, size_t p) const { return heads_[static_cast<size_t>(head_off_[b]) + p]; }
  size_t positions(int b) const { return static_cast<size_t>(head_off_[b + 1] - head_off_[b]); }
  /// Batches: kBatch consecutive samples of an operating point (point_first: each point's first
  /// group), the last of a point's batches shorter. The constant data go to `data` when given (a
  /// workspace's buffer, reused from solve to solve; it must outlive the kernels), else to their own.
  FrequencyKernels(const std::vector<std::unique_ptr<FrequencyBlock>>& blocks,
                   const std::vector<std::vector<int>>& group_blocks, const std::vector<int>& point_first,
                   detail::LaneBuffer* data = nullptr, int threads = 1)
      : blocks_(blocks), groups_(group_blocks), data_(data ? *data : own_data_), threads_(std::max(1, threads)) {
    const int ng = static_cast<int>(groups_.size());
    for (size_t pt = 0; pt < point_first.size(); ++pt) {
      const int end = pt + 1 < point_first.size() ? point_first[pt + 1] : ng;
      point_batch0_.push_back(static_cast<int>(bstart_.size()));
      for (int g0 = point_first[pt]; g0 < end; g0 += kBatch) {
        bstart_.push_back(g0);
        bpoint_.push_back({static_cast<int>(pt), g0 - point_first[pt]});
      }
    }
    if (bstart_.empty() || bstart_[0] != 0) {  // (no points: every kBatch groups)
      bstart_.clear();
      bpoint_.clear();
      for (int g0 = 0; g0 < ng; g0 += kBatch) bstart_.push_back(g0);
    }
    bstart_.push_back(ng);
    batch_of_.assign(static_cast<size_t>(ng), 0);
    for (size_t b = 0; b + 1 < bstart_.size(); ++b) {
      for (int g = bstart_[b]; g < bstart_[b + 1]; ++g) batch_of_[g] = static_cast<int>(b);
      shape_.push_back(classify(bstart_[b], bstart_[b + 1] - bstart_[b]));
      head_off_.push_back(static_cast<int>(heads_.size()));
      for (int j : groups_[bstart_[b]]) heads_.push_back({blocks_[j]->num_local(), blocks_[j]->gamma(), &blocks_[j]->extras_list()});
    }
    head_off_.push_back(static_cast<int>(heads_.size()));
    layout(threads);
    u0_lanes_.resize(kMaxG * shape_.size());
  }
  /// From now on back_t forms its du lanes with fn(point, first frequency, out) (every batch must
  /// be batched, on points) instead of reading them from du.
  void set_direction_map(std::function<void(int, int, lanes::V*)> fn) {
    direction_map_ = std::move(fn);
    prep_lanes_.resize(2 * kMaxG * shape_.size());
  }
  /// With a direction map: the corrector's group right-hand sides rg' + target rs of the batch of
  /// point pi at frequencies k0 … (the predictor's back_t kept rg' and rs in lanes), into gv.
  void corrector_lanes(int pi, int k0, double target, lanes::V* gv) const {
    const int b = point_batch0_[static_cast<size_t>(pi)] + k0 / kBatch;
    const V* keep = prep_lanes_.data() + static_cast<size_t>(b) * 2 * kMaxG;
    dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
      constexpr int D2 = batch::FrequencyDirection<decltype(n)::value, decltype(r)::value, decltype(q)::value>::D2;
      const V tv = lanes::splat(target);
      for (int t = 0; t < D2; ++t) gv[t] = keep[t] + tv * keep[kMaxG + t];  // (no γ: direction maps come with fused passes)
    });
  }
  bool on_points() const { return bpoint_.size() + 1 == bstart_.size(); }
  /// The first group of each batch (the core's batches, CoreProblem::batch_starts).
  std::vector<int> batch_starts() const { return {bstart_.begin(), bstart_.end() - 1}; }
  /// Whether a lane set is one whole batch of the lane store with shape `code` (a fused set must be).
  bool stored_batch(const LaneSet& ls, int code) const {
    const int b = whole_batch(ls);
    return b >= 0 && shape_[b] == code;
  }
  bool stored(int j) const override { return shape_[batch_of_[block_group_[j]]] != 0; }
  void prepare(detail::Workspace<cd>& ws) const override { ws.lanes.reserve(state_size_, threads_); }
  void read(const detail::Workspace<cd>& ws, int j, Field f, Eigen::MatrixXcd& out) const override {
    const int n = blocks_[j]->size();
    with_block_state(ws, j, [&](const auto& st, int lane, int) {
      const auto& H = field(st, f);
      out.resize(n, n);
      int k = 0;
      for (int c = 0; c < n; ++c) {
        out(c, c) = cd(H.d[c][lane], 0.0);
        for (int r = c + 1; r < n; ++r, ++k) {
          out(r, c) = cd(H.o[k].re[lane], H.o[k].im[lane]);
          out(c, r) = std::conj(out(r, c));
        }
      }
    });
  }
  void write(detail::Workspace<cd>& ws, int j, Field f, const Eigen::MatrixXcd& in) const override {
    const int n = blocks_[j]->size();
    with_block_state(ws, j, [&](auto& st, int lane, int end) {
      auto& H = field(st, f);
      int k = 0;  // (the Hermitian part of in)
      for (int c = 0; c < n; ++c) {
        for (int l = lane; l < end; ++l) H.d[c][l] = in(c, c).real();
        for (int r = c + 1; r < n; ++r, ++k) {
          const cd v = 0.5 * (in(r, c) + std::conj(in(c, r)));
          for (int l = lane; l < end; ++l) {
            H.o[k].re[l] = v.real();
            H.o[k].im[l] = v.imag();
          }
        }
      }
    });
  }
  void correct(detail::Workspace<cd>& ws, int j, const Eigen::MatrixXcd& Wc, Eigen::VectorXd& rgc) const override {
    const int g = block_group_[j], b = batch_of_[g];
    dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
      correct_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, j, Wc, rgc);
    });
  }
  template <int N, int R, int Q>
  void correct_t(detail::Workspace<cd>& ws, int j, const Eigen::MatrixXcd& Wc, Eigen::VectorXd& rgc) const {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int D2 = D::D2, NE = D::NE, G = D::G;
    const int g = block_group_[j], b = batch_of_[g];
    const int lane = g - bstart_[b], end = lane_end(g);
    State<N, R, Q>& st = state<N, R, Q>(ws, b, static_cast<size_t>(block_pos_[j]));
    const FrequencyBlock& b0 = *blocks_[j];
    const bool gamma = b0.gamma();
    lanes::CMat<N, N> W;
    W.set_zero();
    for (int c = 0; c < N; ++c)
      for (int r = 0; r < N; ++r)
        for (int l = lane; l < end; ++l) {
          W(r, c).re[l] = Wc(r, c).real();
          W(r, c).im[l] = Wc(r, c).imag();
          st.W(r, c).re[l] += Wc(r, c).real();
          st.W(r, c).im[l] += Wc(r, c).imag();
        }
    V rgv[G] = {}, gl[NE] = {};
    const lanes::CMat<N, R>& K = data<N, R, Q>(b, static_cast<size_t>(block_pos_[j])).K;
    D::adjoint(W, K, b0.extras_list(), gamma, rgv, gl);
    if (b0.num_local() > 0) {
      D::subtract_local_from_sz(st.HllL, batch::unpacked(st.Sinv), batch::unpacked(st.Z), K, b0.extras_list(), gl, rgv);
      for (int s2 = 0; s2 < NE; ++s2)
        for (int l = lane; l < end; ++l) st.rl[s2][l] += gl[s2][l];
    }
    const int gdim = D2 + (gamma ? 1 : 0);
    rgc.resize(gdim);
    for (int t = 0; t < gdim; ++t) rgc(t) = rgv[t][lane];
  }
  void keep_direction(detail::Workspace<cd>& ws, std::vector<double>& buf, bool save, int threads) const override {
    buf.resize(dir_size_);
    each_batch_parallel(threads, 16, [&](int b, auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      using St = State<N, R, Q>;
      double* at = buf.data() + dir_off_[b];
      for (size_t p = 0; p < groups_[bstart_[b]].size(); ++p) {
        St& st = state<N, R, Q>(ws, b, p);
        auto copy = [&](auto& field) {
          const std::size_t bytes = sizeof field;
          if (save) std::memcpy(at, static_cast<const void*>(&field), bytes);
          else std::memcpy(static_cast<void*>(&field), at, bytes);
          at += bytes / sizeof(double);
        };
        copy(st.dS);
        copy(st.dZ);
        if (blocks_[groups_[bstart_[b]][p]]->num_local() > 0) copy(st.dl);
      }
    });
  }
  void read_local(const detail::Workspace<cd>& ws, int j, Eigen::VectorXd& l) const override {
    l.resize(blocks_[j]->num_local());
    with_block_state(ws, j, [&](const auto& st, int lane, int) {
      for (Eigen::Index s = 0; s < l.size(); ++s) l(s) = st.l[s][lane];
    });
  }
  void write_local(detail::Workspace<cd>& ws, int j, const Eigen::VectorXd& l) const override {
    with_block_state(ws, j, [&](auto& st, int lane, int end) {
      for (Eigen::Index s = 0; s < l.size(); ++s)
        for (int ln = lane; ln < end; ++ln) st.l[s][ln] = l(s);
    });
  }
  bool warm_start(detail::Workspace<cd>& ws, int g0, int count, double z_factor) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      warm_start_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, g0, count, z_factor);
    });
  }
  template <int N, int R, int Q>
  void warm_start_t(detail::Workspace<cd>& ws, int g0, int count, double z_factor) const {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int NE = D::NE, G = D::G;
    const int b = batch_of_[g0];
    const size_t npos = positions(b);
    const bool gamma = head(b, 0).gamma();
    V uv[G] = {};
    gather_groups(uv, ws.u, D::D2 + (gamma ? 1 : 0), g0, count);
    const V zero{}, zf = lanes::splat(z_factor);
    for (size_t p = 0; p < npos; ++p) {
      State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
      const Data<N, R, Q>& dt = data<N, R, Q>(b, p);
      const Head& b0 = head(b, p);
      const V zero_l[NE] = {};
      lanes::CMat<N, N> S;
      gather_at(S, g0, count, p, [&](int j) { return blocks_[j]->F0_data(); });
      D::add_linear(dt.K, b0.extras_list(), gamma, uv, b0.num_local() > 0 ? st.l : zero_l, S);  // F(u, l)
      batch::hermitian_part(S);
      V lmin, amax;
      batch::eigenvalue_range(S, lmin, amax);
      const V floor = 1e-3 * (1.0 + amax);
      const V shift = lmin < floor ? floor - lmin : zero;
      for (int i = 0; i < N; ++i) S(i, i).re += shift;
      bool ok[kLanes];  // (S is definite now: its smallest eigenvalue is the floor)
      std::fill(ok, ok + kLanes, true);
      lanes::CMat<N, N> X, Si;
      batch::cholesky_inverse(S, X, ok);
      batch::gram_lower(X, Si);
      for (int e = 0; e < N * N; ++e) Si.a[e] = zf * Si.a[e];
      batch::pack(S, st.S);
      batch::pack(Si, st.Z);
    }
  }
  bool constant_terms(detail::Workspace<cd>& ws, int g0, int count, double* f0_sq) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      using D = batch::FrequencyDirection<N, R, Q>;
      constexpr int NE = D::NE, G = D::G;
      const int b = batch_of_[g0];
      const bool gamma = head(b, 0).gamma();
      V uv[G] = {};
      gather_groups(uv, ws.u, D::D2 + (gamma ? 1 : 0), g0, count);
      std::copy(std::begin(uv), std::end(uv), u0_lanes_.data() + static_cast<size_t>(b) * kMaxG);
      for (size_t p = 0; p < positions(b); ++p) {
        State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
        const Data<N, R, Q>& dt = data<N, R, Q>(b, p);
        const V zero_l[NE] = {};
        lanes::CMat<N, N> F;  // (the blocks' F0: read once per solve, not kept in lanes)
        gather_at(F, g0, count, p, [&](int j) { return blocks_[j]->F0_data(); });
        D::add_linear(dt.K, head(b, p).extras_list(), gamma, uv, zero_l, F);  // F(u0, 0)
        batch::hermitian_part(F);
        const V sq = batch::squared_norm(F);
        for (int l = 0; l < count; ++l) f0_sq[lane_block(g0, count, l, p)] = sq[l];
        batch::pack(F, st.F0);
      }
    });
  }
  bool cold_start(detail::Workspace<cd>& ws, int g0, int /*count*/, double s, double z) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      const int b = batch_of_[g0];
      const V sv = lanes::splat(s), zv = lanes::splat(z);
      for (size_t p = 0; p < positions(b); ++p) {
        State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
        for (int i = 0; i < N; ++i) {
          st.S.d[i] = sv;
          st.Z.d[i] = zv;
        }
        for (int k = 0; k < N * (N - 1) / 2; ++k) st.S.o[k] = st.Z.o[k] = lanes::zero();
      }
    });
  }
  bool residual(detail::Workspace<cd>& ws, int g0, int count, const double* step, std::vector<char>& ok) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      residual_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, g0, count, step, ok);
    });
  }
  bool schur(detail::Workspace<cd>& ws, std::vector<Eigen::MatrixXd>& Hg, int g0, int count,
             std::vector<char>& ok) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      schur_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, Hg, g0, count, ok);
    });
  }
  bool norms(detail::Workspace<cd>& ws, std::vector<Eigen::MatrixXd>& Hg, int g0, int count) const override {
    std::vector<char> ok;
    return dispatch(g0, [&](auto n, auto r, auto q) {
      schur_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, Hg, g0, count, ok, true);
    });
  }
  bool direction_rhs(detail::Workspace<cd>& ws, std::vector<Eigen::VectorXd>& rg, int g0, int count, bool predictor,
                     double target) const override {
    return dispatch(g0, [&](auto n, auto r, auto q) {
      rhs_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, rg, g0, count, predictor, target);
    });
  }
  bool direction_back(detail::Workspace<cd>& ws, const std::vector<Eigen::VectorXd>& du, int g0, int count,
                      bool predictor, double target, const StepTest* test) const override {
    if (test) {
      test->failing_p->clear();
      test->failing_d->clear();
      if (test->below) test->below->clear();
    }
    return dispatch(g0, [&](auto n, auto r, auto q) {
      back_t<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, du, g0, count, predictor, target, test);
    });
  }

 private:
  using V = lanes::V;
  static constexpr int kLanes = lanes::kLanes;
  /// Calls fn with the batch's (n, r, q) as compile-time constants; false if it has none.
  template <typename Fn>
  bool dispatch(int g0, Fn&& fn) const {
    const int b = batch_of_[g0];
    if (bstart_[b] != g0) return false;
    return dispatch_code(shape_[b], fn);
  }
  template <typename Fn>
  static bool dispatch_code(int code, Fn&& fn) {
    using std::integral_constant;
    switch (code) {
      case 663: fn(integral_constant<int, 6>{}, integral_constant<int, 6>{}, integral_constant<int, 3>{}); return true;
      case 221: fn(integral_constant<int, 2>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{}); return true;
      case 321: fn(integral_constant<int, 3>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{}); return true;
      case 421: fn(integral_constant<int, 4>{}, integral_constant<int, 2>{}, integral_constant<int, 1>{}); return true;
      default: return false;
    }
  }
  /// Lane l's group (lanes past count repeat the last group) and its block at position p.
  static int lane_group(int g0, int count, int l) { return g0 + std::min(l, count - 1); }
  int lane_block(int g0, int count, int l, size_t p) const { return groups_[lane_group(g0, count, l)][p]; }
  int lane_block(const LaneSet& ls, int l, size_t p) const { return groups_[ls.g[l]][p]; }
  /// M = the complex matrices ptr(j) of the lanes' blocks at position p.
  template <typename M, typename F>
  void gather_at(M& out, int g0, int count, size_t p, F&& ptr) const {
    gather_at(out, consecutive(g0, count), p, ptr);
  }
  template <typename M, typename F>
  void gather_at(M& out, const LaneSet& ls, size_t p, F&& ptr) const {
    const cd* src[kLanes];
    for (int l = 0; l < kLanes; ++l) src[l] = ptr(lane_block(ls, l, p));
    batch::gather(out, src);
  }
  /// out[0..n) = the real vectors ptr(j) of the lanes' blocks at position p.
  template <typename F>
  void gather_real(V* out, int n, int g0, int count, size_t p, F&& ptr) const {
    gather_real(out, n, consecutive(g0, count), p, ptr);
  }
  template <typename F>
  void gather_real(V* out, int n, const LaneSet& ls, size_t p, F&& ptr) const {
    const double* src[kLanes];
    for (int l = 0; l < kLanes; ++l) src[l] = ptr(lane_block(ls, l, p));
    batch::gather_rows(n, src, [&](int k) -> V& { return out[k]; });
  }
  /// ptr(j)[0..n) (sized already) = the lanes' values in[0..n), for the lanes < count.
  template <typename F>
  void scatter_real(const V* in, int n, const LaneSet& ls, size_t p, F&& ptr) const {
    double* dst[kLanes];
    for (int l = 0; l < ls.count; ++l) dst[l] = ptr(lane_block(ls, l, p));
    batch::scatter_rows(n, dst, ls.count, [&](int k) -> const V& { return in[k]; });
  }
  /// The lanes' group vectors v[g](0..n) as lanes (n ≤ G).
  template <int G>
  static void gather_groups(V (&out)[G], const std::vector<Eigen::VectorXd>& v, int n, int g0, int count) {
    const double* src[kLanes];
    for (int l = 0; l < kLanes; ++l) src[l] = v[lane_group(g0, count, l)].data();
    batch::gather_rows(std::min(n, G), src, [&](int k) -> V& { return out[k]; });
  }
  /// v[g] (resized to n) = the lanes' values, for the lanes' groups g < g0 + count.
  static void scatter_groups(const V* in, std::vector<Eigen::VectorXd>& v, int n, int g0, int count) {
    double* dst[kLanes];
    for (int l = 0; l < count; ++l) {
      v[g0 + l].resize(n);
      dst[l] = v[g0 + l].data();
    }
    batch::scatter_rows(n, dst, count, [&](int k) -> const V& { return in[k]; });
  }
  // ---- the lane store -----------------------------------------------------------------------
  /// The iteration state of one batch position (one block of each of the batch's 8 groups), in
  /// ws.lanes: the kernels read and write it in place (no gathers).
  template <int N, int R, int Q>
  struct State {
    static constexpr int NZ = N - Q, NE = NZ * NZ, D2 = 2 * R * Q;
    batch::HMat<N> S, Z, Sinv, F0, Rp, dS, dZ;  // Hermitian, packed (F0: the constant term at the map's offset)
    lanes::CMat<N, N> W;
    V l[NE], dl[NE], rdl[NE], rl[NE], gs[NE];
    V HllL[NE * (NE + 1) / 2];  // packed lower (batch::pack_lower); H_ul is not stored: the kernels apply it from S^-1 and Z (SOLVER.md)
  };
  /// What residual_t hands to schur_acc for one batch position (per thread, in cache).
  template <int N>
  struct Hand {
    lanes::CMat<N, N> Si;
    batch::HMat<N> Rp;
  };
  /// The blocks' constant data of one batch position (kernel-owned).
  template <int N, int R, int Q>
  struct Data {
    static constexpr int NE = (N - Q) * (N - Q);
    lanes::CMat<N, R> K;
    V cost[NE];
  };
  template <int N, int R, int Q>
  State<N, R, Q>& state(detail::Workspace<cd>& ws, int b, size_t p) const {
    return reinterpret_cast<State<N, R, Q>*>(ws.lanes.data() + state_off_[b])[p];
  }
  template <int N, int R, int Q>
  const State<N, R, Q>& state(const detail::Workspace<cd>& ws, int b, size_t p) const {
    return reinterpret_cast<const State<N, R, Q>*>(ws.lanes.data() + state_off_[b])[p];
  }
  template <int N, int R, int Q>
  const Data<N, R, Q>& data(int b, size_t p) const {
    return reinterpret_cast<const Data<N, R, Q>*>(data_.data() + data_off_[b])[p];
  }
  /// Lays out the store (offsets per batch) and fills the constant data; a batch's padding lanes
  /// repeat its last group (so that they evolve as its copy).
  void layout(int threads) {
    const int ng = static_cast<int>(groups_.size());
    const int nbatch = static_cast<int>(shape_.size());
    state_off_.assign(nbatch, kNone);
    data_off_.assign(nbatch, kNone);
    dir_off_.assign(nbatch, 0);
    size_t soff = 0, doff = 0, dsize = 0;
    for (int b = 0; b < nbatch; ++b) {
      dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
        constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
        const size_t np = groups_[bstart_[b]].size();
        state_off_[b] = soff;
        data_off_[b] = doff;
        soff += np * sizeof(State<N, R, Q>) / sizeof(double);
        dir_off_[b] = dsize;
        for (size_t p = 0; p < np; ++p)
          dsize += (2 * sizeof(batch::HMat<N>) + (blocks_[groups_[bstart_[b]][p]]->num_local() > 0 ? sizeof(State<N, R, Q>::dl) : 0)) /
                   sizeof(double);
        doff += np * sizeof(Data<N, R, Q>) / sizeof(double);
      });
    }
    state_size_ = soff;
    dir_size_ = dsize;
    data_.reserve(std::max<size_t>(doff, 1));
    block_group_.assign(blocks_.size(), 0);
    block_pos_.assign(blocks_.size(), 0);
    for (int g = 0; g < ng; ++g)
      for (size_t p = 0; p < groups_[g].size(); ++p) {
        block_group_[groups_[g][p]] = g;
        block_pos_[groups_[g][p]] = static_cast<int>(p);
      }
    // The constant data in lanes, in parallel (10 MB at the paper's size: the first touch of a
    // fresh buffer's pages was most of the kernels' set-up).
    each_batch_parallel(threads, 32, [&](int b, auto n, auto r, auto q) {
      constexpr int N = decltype(n)::value, R = decltype(r)::value, Q = decltype(q)::value;
      using Dt = Data<N, R, Q>;
      const int g0 = bstart_[b], count = bstart_[b + 1] - g0;
      for (size_t p = 0; p < groups_[g0].size(); ++p) {
        Dt& d = const_cast<Dt&>(data<N, R, Q>(b, p));
        gather_at(d.K, g0, count, p, [&](int j) { return blocks_[j]->K_data(); });
        if (blocks_[groups_[g0][p]]->num_local() > 0)
          gather_real(d.cost, Dt::NE, g0, count, p, [&](int j) { return blocks_[j]->local_cost().data(); });
        else
          std::fill(std::begin(d.cost), std::end(d.cost), V{});  // (a reused buffer holds another problem's)
      }
    });
  }
  /// fn(b, n, r, q) for every batch b of a compiled shape (n, r, q as dispatch_code gives them),
  /// in parallel work units of `chunk` batches.
  template <typename Fn>
  void each_batch_parallel(int threads, int chunk, Fn&& fn) const {
    const int nbatch = static_cast<int>(shape_.size());
    detail::parallel_for((nbatch + chunk - 1) / chunk, threads, [&](int c, int) {
      for (int b = c * chunk; b < std::min(nbatch, (c + 1) * chunk); ++b)
        dispatch_code(shape_[b], [&](auto n, auto r, auto q) { fn(b, n, r, q); });
    });
  }
  /// The lanes a write of group g's lane touches: its own, and the padding lanes after it when
  /// g is the last group of its batch.
  int lane_end(int g) const {
    const int b = batch_of_[g];
    return g == bstart_[b + 1] - 1 ? kLanes : g - bstart_[b] + 1;
  }
  /// fn(st, lane, end): block j's state record, its lane, and the end of the lanes a write of
  /// it covers (lane_end).
  template <typename WsT, typename Fn>
  void with_block_state(WsT& ws, int j, Fn&& fn) const {
    const int g = block_group_[j], b = batch_of_[g];
    dispatch_code(shape_[b], [&](auto n, auto r, auto q) {
      fn(state<decltype(n)::value, decltype(r)::value, decltype(q)::value>(ws, b, static_cast<size_t>(block_pos_[j])),
         g - bstart_[b], lane_end(g));
    });
  }
  /// The record's matrix for a Field.
  template <typename St>
  static auto& field(St& st, Field f) {
    switch (f) {
      case Field::S: return st.S;
      case Field::Z: return st.Z;
      case Field::dS: return st.dS;
      case Field::dZ: return st.dZ;
      case Field::F0: break;
    }
    return st.F0;
  }
  /// The batch a lane set is, whole (the fused pass's sets are: its lanes past count are the
  /// batch's padding lanes, copies of its last group, written back as such); -1 if it is not.
  int whole_batch(const LaneSet& ls) const {
    const int b = batch_of_[ls.g[0]];
    return bstart_[b] == ls.g[0] && bstart_[b + 1] - bstart_[b] == ls.count ? b : -1;
  }

  template <int N, int R, int Q>
  /// With guv_out (G lanes): the batch's 𝒜_u*(Z) lanes go there instead of into ws.gu.
  /// With hand (npos entries): each position's S^-1 and Rp also go there, and to the store by
  /// streaming stores (the caller's schur_acc reads them from hand).
  void residual_t(detail::Workspace<cd>& ws, int g0, int count, const double* step, std::vector<char>& ok,
                  V* guv_out = nullptr, const V* uv_in = nullptr, Hand<N>* hand = nullptr) const {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int D2 = D::D2, NE = D::NE, G = D::G;
    const int b = batch_of_[g0];
    const size_t npos = positions(b);
    const bool gamma = head(b, 0).gamma();
    const int gdim = D2 + (gamma ? 1 : 0);
    V uv[G] = {}, guv[G] = {};
    if (uv_in) std::copy(uv_in, uv_in + G, uv);
    else gather_groups(uv, ws.u, gdim, g0, count);
    // F(u, l) = F(u0, 0) + the linear part at (u - u0, l): the packed st.F0, not the constant
    // data's full F0 (half the bytes, and st.F0 is read for the trace anyway).
    const V* u0 = u0_lanes_.data() + static_cast<size_t>(b) * kMaxG;
    for (int t = 0; t < gdim; ++t) uv[t] = uv[t] - u0[t];
    for (size_t p = 0; p < npos; ++p) {
      State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
      const Data<N, R, Q>& dt = data<N, R, Q>(b, p);
      const lanes::CMat<N, R>& K = dt.K;
      const Head& b0 = head(b, p);
      const int nl = b0.num_local();
      const V zero_l[NE] = {};
      if (step) {  // the last iteration's update (packed: the same operations on the lower triangle)
        const V ap = lanes::splat(step[0]), ad = lanes::splat(step[1]);
        for (int i = 0; i < N; ++i) {
          st.S.d[i] = st.S.d[i] + ap * st.dS.d[i];
          st.Z.d[i] = st.Z.d[i] + ad * st.dZ.d[i];
        }
        for (int k = 0; k < N * (N - 1) / 2; ++k) {
          st.S.o[k] = st.S.o[k] + ap * st.dS.o[k];
          st.Z.o[k] = st.Z.o[k] + ad * st.dZ.o[k];
        }
        if (nl > 0)
          for (int s2 = 0; s2 < NE; ++s2) st.l[s2] = st.l[s2] + ap * st.dl[s2];
      }
      const lanes::CMat<N, N> S = batch::unpacked(st.S), Z = batch::unpacked(st.Z);
      V sums[6] = {};
      sums[detail::Workspace<cd>::kF0Z] = batch::real_trace(st.F0, Z);
      sums[detail::Workspace<cd>::kSZ] = batch::real_trace(S, Z);
      lanes::CMat<N, N> F;
      batch::unpack(st.F0, F);
      D::add_linear(K, b0.extras_list(), gamma, uv, nl > 0 ? st.l : zero_l, F);  // F = F(u, l)
      for (int e = 0; e < N * N; ++e) F.a[e] = F.a[e] - S.a[e];
      batch::hermitian_part(F);  // Rp
      sums[detail::Workspace<cd>::kRp] = batch::squared_norm(F);
      bool okl[kLanes];
      std::fill(okl, okl + kLanes, true);
      lanes::CMat<N, N> X, Si;
      batch::cholesky_inverse(S, X, okl);
      batch::gram_lower(X, Si);
      if (hand) {
        batch::pack(F, hand[p].Rp);
        batch::pack<true>(F, st.Rp);
        hand[p].Si = Si;
        batch::pack<true>(Si, st.Sinv);
      } else {
        batch::pack(F, st.Rp);
        batch::pack(Si, st.Sinv);
      }
      {  // Z ≻ 0 (a Cholesky test)
        V dinv[N];
        X = Z;
        batch::cholesky_in_place(X, dinv, okl);
      }
      V gl[NE] = {};
      D::adjoint(Z, K, b0.extras_list(), gamma, guv, gl);
      for (int ln = 0; ln < count; ++ln)
        if (!okl[ln]) ok[lane_block(g0, count, ln, p)] = 0;
      if (nl > 0) {
        for (int s = 0; s < NE; ++s) {
          V rdl = dt.cost[s];
          sums[detail::Workspace<cd>::kCost] += rdl * st.l[s];
          rdl -= gl[s];
          sums[detail::Workspace<cd>::kRdl] += rdl * rdl;
          sums[detail::Workspace<cd>::kGl] += gl[s] * gl[s];
          st.rdl[s] = rdl;
        }
      }
      for (int ln = 0; ln < count; ++ln) {
        auto& out = ws.sums[lane_block(g0, count, ln, p)];
        for (int k = 0; k < 6; ++k) out[k] = sums[k][ln];
      }
    }
    if (hand) lanes::fence();
    if (guv_out) std::copy(std::begin(guv), std::end(guv), guv_out);
    else scatter_groups(guv, ws.gu, gdim, g0, count);
  }
  template <int N, int R, int Q>
  void rhs_t(detail::Workspace<cd>& ws, std::vector<Eigen::VectorXd>& rg, int g0, int count, bool predictor,
             double target) const {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int D2 = D::D2, NE = D::NE, G = D::G;
    const int b = batch_of_[g0];
    const size_t npos = positions(b);
    const bool gamma = head(b, 0).gamma();
    const int gdim = D2 + (gamma ? 1 : 0);
    if (!predictor) {  // back_t prepared all but the target's terms (rs, gs)
      if (!direction_map_)  // (else corrector_lanes forms rg' + target rs in lanes)
        for (int g = g0; g < g0 + count; ++g) rg[g] += target * ws.rs[g];
      const V tv = lanes::splat(target);
      for (size_t p = 0; p < npos; ++p) {
        if (head(b, p).num_local() == 0) continue;
        State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
        for (int s = 0; s < NE; ++s) st.rl[s] = st.rl[s] + tv * st.gs[s];
      }
      return;
    }
    V rgv[G] = {};
    for (size_t p = 0; p < npos; ++p) {
      State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
      const lanes::CMat<N, N> Si = batch::unpacked(st.Sinv), Z = batch::unpacked(st.Z);
      predictor_rhs<N, R, Q>(st, head(b, p), Si, Z, data<N, R, Q>(b, p).K, rgv, nullptr);
    }
    lanes::fence();
    scatter_groups(rgv, rg, gdim, g0, count);
  }
  template <int N, int R, int Q>
  void back_t(detail::Workspace<cd>& ws, const std::vector<Eigen::VectorXd>& du, int g0, int count,
              bool predictor, double target, const StepTest* test) const {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int D2 = D::D2, NE = D::NE, G = D::G;
    const int b = batch_of_[g0];
    const size_t npos = positions(b);
    const bool gamma = head(b, 0).gamma();
    const int gdim = D2 + (gamma ? 1 : 0);
    V duv[G] = {};
    if (direction_map_) direction_map_(bpoint_[static_cast<size_t>(b)].first, bpoint_[static_cast<size_t>(b)].second, duv);
    else gather_groups(duv, du, gdim, g0, count);
    thread_local std::vector<std::vector<int>> fail_p, fail_d, below;  // per position
    if (test) {
      fail_p.resize(npos);
      fail_d.resize(npos);
      below.resize(npos);
      for (size_t p = 0; p < npos; ++p) {
        fail_p[p].clear();
        fail_d[p].clear();
        below[p].clear();
      }
    }
    // The predictor's pass with the step test (not back_steps' first batch) also prepares the
    // corrector's first half but for its target terms: W' = W - S^-1 dSa dZa, rl' and rg' (its
    // local solve and 𝒜*), and the target's parts: gs = 𝒜_l*(S^-1), rs = 𝒜_u*(S^-1) - H_ul
    // H_ll^-1 gs. direction_rhs (corrector) then adds target × (rs, gs); the corrector's back
    // forms W = W' + target S^-1.
    const bool prepare = predictor && test;
    V rgw[G] = {}, rgs[G] = {};
    const V tv = lanes::splat(target);
    for (size_t p = 0; p < npos; ++p) {
      // The products write locals only (A, dZ, M), so they do not alias the store they read.
      State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
      const lanes::CMat<N, R>& K = data<N, R, Q>(b, p).K;
      const lanes::CMat<N, N> Si = batch::unpacked(st.Sinv), Z = batch::unpacked(st.Z);
      lanes::CMat<N, N> A, dZ;
      // dZ starts as W: the predictor's, or the corrector's W' + target S^-1 (not stored:
      // back_steps may run a batch twice).
      if (predictor) dZ = st.W;
      else
        for (int e = 0; e < N * N; ++e) dZ.a[e] = st.W.a[e] + tv * Si.a[e];
      lanes::CMat<N, N>& W = st.W;  // (prepare's W', predictor only)
      const Head& b0 = head(b, p);
      const bool local = b0.num_local() > 0;
      const V zero_l[NE] = {};
      A.set_zero();
      if (local) {  // dl = H_ll^-1 (rl - H_lu du), then A = the linear part at (du, dl)
        D::add_coupling(K, duv, A);
        V hl[NE], rl[NE];  // H_lu du, then rl - H_lu du
        D::local_part(Si, A, Z, b0.extras_list(), hl);
        for (int s = 0; s < NE; ++s) rl[s] = st.rl[s] - hl[s];
        V dl[NE];
        batch::llt_solve<NE>(st.HllL, rl, dl);
        lanes::stream_n(st.dl, dl, NE);
        D::add_extras(b0.extras_list(), gamma, duv, dl, A);
      } else {
        D::add_linear(K, b0.extras_list(), gamma, duv, zero_l, A);
      }
      D::back_into(Si, Z, A, dZ);
      batch::add_packed(st.Rp, A);  // dS = A + Rp
      batch::pack<true>(A, st.dS);
      batch::pack<true>(dZ, st.dZ);
      if (prepare) {
        lanes::CMat<N, N> M;
        batch::mul(Si, A, M);
        batch::mul_sub(M, dZ, W);  // W' = W - S^-1 dSa dZa (in the store: prepare implies predictor)
        V glw[NE] = {}, gls[NE] = {};
        D::adjoint(W, K, b0.extras_list(), gamma, rgw, glw);
        D::adjoint(Si, K, b0.extras_list(), gamma, rgs, gls);
        if (local) {
          for (int s2 = 0; s2 < NE; ++s2) glw[s2] = glw[s2] - st.rdl[s2];  // rl'
          D::subtract_local_from_sz(st.HllL, Si, Z, K, b0.extras_list(), glw, rgw);
          D::subtract_local_from_sz(st.HllL, Si, Z, K, b0.extras_list(), gls, rgs);
          lanes::stream_n(st.rl, glw, NE);
          lanes::stream_n(st.gs, gls, NE);
        }
      }
      if (!predictor && !test) continue;
      const batch::HMat<N>& S = st.S;  // (read packed)
      if (predictor) {
        const V t[3] = {batch::real_trace(S, dZ), batch::real_trace(A, Z), batch::real_trace(A, dZ)};
        for (int ln = 0; ln < count; ++ln)
          for (int k = 0; k < 3; ++k) ws.aff[lane_block(g0, count, ln, p)][k] = t[k][ln];
      }
      if (test) {  // the step-length test on the fresh direction (definite)
        bool okp[kLanes], okd[kLanes];
        std::fill(okp, okp + kLanes, true);
        std::fill(okd, okd + kLanes, true);
        bool all = false;  // every lane definite at aspire, hence at the (smaller) alphas
        if (test->below) {
          batch::definite(S, A, test->aspire_p, okp);
          batch::definite(Z, dZ, test->aspire_d, okd);
          all = true;
          for (int l = 0; l < count; ++l)
            if (!okp[l] || !okd[l]) {
              below[p].push_back(lane_block(g0, count, l, p));
              all = false;
            }
          std::fill(okp, okp + kLanes, true);
          std::fill(okd, okd + kLanes, true);
        }
        if (!all) {
          batch::definite(S, A, test->alpha_p, okp);
          batch::definite(Z, dZ, test->alpha_d, okd);
        }
        for (int l = 0; l < count; ++l) {
          if (!okp[l]) fail_p[p].push_back(lane_block(g0, count, l, p));
          if (!okd[l]) fail_d[p].push_back(lane_block(g0, count, l, p));
        }
      }
    }
    lanes::fence();
    if (prepare && direction_map_) {  // (kept in lanes for the corrector's right-hand side: corrector_lanes)
      V* keep = prep_lanes_.data() + static_cast<size_t>(b) * 2 * kMaxG;
      std::copy(std::begin(rgw), std::end(rgw), keep);
      std::copy(std::begin(rgs), std::end(rgs), keep + kMaxG);
    } else if (prepare) {
      scatter_groups(rgw, ws.rg, gdim, g0, count);
      scatter_groups(rgs, ws.rs, gdim, g0, count);
    }
    if (test)  // position by position, lane by lane (StepTest's order)
      for (size_t p = 0; p < npos; ++p) {
        test->failing_p->insert(test->failing_p->end(), fail_p[p].begin(), fail_p[p].end());
        test->failing_d->insert(test->failing_d->end(), fail_d[p].begin(), fail_d[p].end());
        if (test->below) test->below->insert(test->below->end(), below[p].begin(), below[p].end());
      }
  }
  /// n·100 + r·10 + q if the batch's blocks all have one of the compiled shapes and every group
  /// has blocks of the same kinds in the same order (position p: same local directions and γ),
  /// else 0.
  int classify(int g0, int count) const {
    std::vector<int> gs(static_cast<size_t>(count));
    for (int l = 0; l < count; ++l) gs[static_cast<size_t>(l)] = g0 + l;
    return classify_groups(gs);
  }
  int classify_groups(const std::vector<int>& gs) const {
    const std::vector<int>& first = groups_[gs[0]];
    if (first.empty()) return 0;
    const FrequencyBlock& b0 = *blocks_[first[0]];
    const int code = b0.size() * 100 + b0.rows() * 10 + b0.cols();
    if (code != 663 && code != 221 && code != 321 && code != 421) return 0;
    const int nz = b0.size() - b0.cols();
    for (int g : gs) {
      if (groups_[g].size() != first.size()) return 0;
      for (size_t p = 0; p < first.size(); ++p) {
        const FrequencyBlock& a = *blocks_[first[p]];
        const FrequencyBlock& b = *blocks_[groups_[g][p]];
        if (b.size() != b0.size() || b.rows() != b0.rows() || b.cols() != b0.cols() ||
            b.num_local() != a.num_local() || b.gamma() != a.gamma() || (b.num_local() != 0 && b.num_local() != nz * nz))
          return 0;
      }
    }
    return code;
  }
  /// With norms: at S^-1 = Z = I, without the elimination, each block's Hll into pb.Hll.
  template <int N, int R, int Q>
  void schur_t(detail::Workspace<cd>& ws, std::vector<Eigen::MatrixXd>& Hg, int g0, int count,
               std::vector<char>& ok, bool norms = false) const {
    using S = batch::FrequencySchur<N, R, Q>;
    constexpr int D2 = S::D2;
    thread_local std::unique_ptr<typename S::Acc> accp;
    if (!accp) accp = std::make_unique<typename S::Acc>();
    typename S::Acc& acc = *accp;
    schur_acc<N, R, Q>(ws, consecutive(g0, count), ok, norms, acc);
    const bool gamma = blocks_[groups_[g0][0]]->gamma();
    const int gdim = D2 + (gamma ? 1 : 0);
    // acc's lower triangle is the group's matrix (the elimination and the (Re, Im) block leave
    // the upper one incomplete): copied out column by column, then mirrored.
    double* dst[kLanes];
    for (int l = 0; l < count; ++l) {
      Hg[g0 + l].resize(gdim, gdim);
      dst[l] = Hg[g0 + l].data();
    }
    for (int c = 0; c < gdim; ++c) {
      batch::scatter_rows(gdim - c, dst, count, [&](int r) -> const V& { return acc(c + r, c); });
      for (int l = 0; l < count; ++l) dst[l] += gdim + 1;
    }
    for (int l = 0; l < count; ++l) {
      Eigen::MatrixXd& H = Hg[g0 + l];
      for (int c = 1; c < gdim; ++c)
        for (int r = 0; r < c; ++r) H(r, c) = H(c, r);
    }
  }
  /// The predictor's first half for a batch position's blocks (st; b0 its first lane's block):
  /// W = -Z - S^-1 Rp Z and rl = gl - rdl (gl = 𝒜_l*(W)) into st; rgv += 𝒜*(W) - H_ul H_ll^-1 rl
  /// (with the position's factor st.HllL and H_ul = cross, or applied from S^-1 and Z without it,
  /// when it has local variables). hll, rp: H_ll's factor and Rp if not st's (the same values, not
  /// yet read back from the store).
  template <int N, int R, int Q>
  static void predictor_rhs(State<N, R, Q>& st, const Head& b0, const lanes::CMat<N, N>& Si,
                            const lanes::CMat<N, N>& Z, const lanes::CMat<N, R>& K, V* rgv,
                            const lanes::RMat<2 * R * Q, (N - Q) * (N - Q)>* cross, const V* hll = nullptr,
                            const batch::HMat<N>* rp = nullptr) {
    using D = batch::FrequencyDirection<N, R, Q>;
    constexpr int D2 = D::D2, NE = D::NE;
    const lanes::CMat<N, N> Rp = batch::unpacked(rp ? *rp : st.Rp);
    lanes::CMat<N, N> W;
    V gl[NE] = {}, rl[NE];
    D::rhs_predictor(Si, Z, Rp, K, b0.extras_list(), b0.gamma(), W, rgv, gl);
    static_assert(sizeof W == 2 * N * N * sizeof(V));
    lanes::stream_n(&st.W.a[0].re, &W.a[0].re, 2 * N * N);
    if (b0.num_local() == 0) return;
    for (int s = 0; s < NE; ++s) rl[s] = gl[s] - st.rdl[s];
    if (!hll) hll = st.HllL;
    if (cross) batch::subtract_local<D2, NE>(hll, cross->a, rl, rgv);
    else D::subtract_local_from_sz(hll, Si, Z, K, b0.extras_list(), rl, rgv);
    lanes::stream_n(st.rl, rl, NE);
  }
  /// acc = the lanes' group Schur matrices (lower triangle; with the local elimination unless
  /// norms) and each block's HllL (norms: the start rule's maxima of Hll at S^-1 = Z = I, into
  /// ws.local_norms).
  /// With rg: also the predictor's first half (rhs_t's, same formulas) into rg and the blocks.
  template <int N, int R, int Q>
  /// With rgv_out (and rg): the predictor's lanes go there instead of into rg.
  void schur_acc(detail::Workspace<cd>& ws, const LaneSet& ls, std::vector<char>& ok, bool norms,
                 typename batch::FrequencySchur<N, R, Q>::Acc& acc, std::vector<Eigen::VectorXd>* rg = nullptr,
                 V* rgv_out = nullptr, const Hand<N>* hand = nullptr) const {
    using S = batch::FrequencySchur<N, R, Q>;
    constexpr int D2 = S::D2, NE = S::NE, G = S::G;
    // The first position assigns acc's D2 × D2 lower triangle (no 87 KB clear per batch); the γ
    // row and column, and the eliminate's 4 × 4 diagonal tiles above the diagonal (which it reads
    // and writes, nobody else reads) start at zero.
    for (int t = 0; t < G; ++t) acc(D2, t) = acc(t, D2) = V{};
    for (int c0 = 0; c0 < D2; c0 += 4)
      for (int j = 1; j < 4; ++j)
        for (int i = 0; i < j; ++i) acc(c0 + i, c0 + j) = V{};
    const int count = ls.count;
    const int b = whole_batch(ls);  // (the core's batches and plan_fused's sets are whole batches)
    const size_t npos = positions(b);
    const bool gamma = head(b, 0).gamma();
    V rgv[G] = {};
    for (size_t p = 0; p < npos; ++p) {
      State<N, R, Q>& st = state<N, R, Q>(ws, b, p);
      lanes::CMat<N, N> Si, Z;
      if (norms) {
        Si.set_zero();
        for (int i = 0; i < N; ++i) Si(i, i) = batch::splat(cd(1));
        Z = Si;
      } else {
        if (hand) Si = hand[p].Si;
        else batch::unpack(st.Sinv, Si);
        batch::unpack(st.Z, Z);
      }
      const lanes::CMat<N, R>& K = data<N, R, Q>(b, p).K;
      const Head& b0 = head(b, p);
      auto add = [&](bool g, lanes::RMat<D2, NE>* cross, lanes::RMat<NE, NE>* Hll) {
        if (p == 0) S::template add<true>(Si, Z, K, b0.extras_list(), g, acc, cross, Hll);
        else S::add(Si, Z, K, b0.extras_list(), g, acc, cross, Hll);
      };
      if (b0.num_local() == 0) {
        add(gamma, nullptr, nullptr);
        if (norms)
          for (int l = 0; l < count; ++l) ws.local_norms[static_cast<size_t>(lane_block(ls, l, p))] = {0.0, 0.0};
        if (rg) predictor_rhs<N, R, Q>(st, b0, Si, Z, K, rgv, nullptr, nullptr, hand ? &hand[p].Rp : nullptr);
        continue;
      }
      lanes::RMat<D2, NE> cross;
      lanes::RMat<NE, NE> Hll;
      add(false, &cross, &Hll);
      if (norms) {  // (the start rule's terms, as the core forms them from Hll)
        const V* cost = data<N, R, Q>(b, p).cost;
        V fmax{}, rmax{};
        for (int s = 0; s < NE; ++s) {
          const V h = Hll(s, s);
          const V fi = batch::sqrt(h > V{} ? h : V{});
          const V c = cost[s] < V{} ? -cost[s] : cost[s];
          const V ratio = (1.0 + c) / (1.0 + fi);
          fmax = fi > fmax ? fi : fmax;
          rmax = ratio > rmax ? ratio : rmax;
        }
        for (int l = 0; l < count; ++l) ws.local_norms[static_cast<size_t>(lane_block(ls, l, p))] = {fmax[l], rmax[l]};
        continue;
      }
      bool okl[kLanes];
      std::fill(okl, okl + kLanes, true);
      S::eliminate(Hll, cross, acc, okl);
      for (int l = 0; l < count; ++l)
        if (!okl[l]) ok[lane_block(ls, l, p)] = 0;
      V hp[NE * (NE + 1) / 2];
      batch::pack_lower<NE>(Hll.a, hp);
      lanes::stream_n(st.HllL, hp, NE * (NE + 1) / 2);
      if (rg) predictor_rhs<N, R, Q>(st, b0, Si, Z, K, rgv, &cross, hp, hand ? &hand[p].Rp : nullptr);
    }
    lanes::fence();
    if (rg && rgv_out) std::copy(std::begin(rgv), std::end(rgv), rgv_out);
    else if (rg) scatter_groups(rgv, *rg, D2 + (gamma ? 1 : 0), ls.g[0], count);
  }
  const std::vector<std::unique_ptr<FrequencyBlock>>& blocks_;
  const std::vector<std::vector<int>>& groups_;
  std::vector<Head> heads_;    ///< per batch and position (head_off_)
  std::vector<int> head_off_;  ///< per batch: its first entry of heads_, then their number
  std::vector<int> shape_;  ///< per batch: its shape code, 0 if it runs block by block
  static constexpr size_t kNone = ~size_t(0);
  std::vector<size_t> state_off_, data_off_;  ///< per batch: its records' offset (doubles), kNone if unbatched
  size_t state_size_ = 0;                     ///< doubles of ws.lanes
  std::vector<size_t> dir_off_;               ///< per batch: its directions' offset in keep_direction's buffer
  size_t dir_size_ = 0;                       ///< doubles of that buffer
  detail::LaneBuffer own_data_;
  detail::LaneBuffer& data_;  ///< the Data records (own_data_ or a workspace's)
  int threads_ = 1;           ///< the solve's threads (zeroing a recycled store)
  std::vector<int> block_group_, block_pos_;
  std::vector<int> bstart_;    ///< first group of each batch, then the number of groups
  std::vector<std::pair<int, int>> bpoint_;  ///< per batch: its point and first frequency (empty without points)
  /// When set (set_direction_map): forms a batch's du lanes (point, first frequency, out), which
  /// back_t then does not gather from du.
  std::function<void(int, int, lanes::V*)> direction_map_;
  static constexpr int kMaxG = batch::FrequencyDirection<6, 6, 3>::G;  ///< the largest compiled shape's (663) group dimension
  mutable std::vector<V> prep_lanes_;         ///< per batch: rg' and rs lanes (kMaxG each)
  mutable std::vector<V> u0_lanes_;           ///< per batch: u at x = 0 (kMaxG lanes; constant_terms)
  std::vector<int> point_batch0_;             ///< per point: its first batch
  std::vector<int> batch_of_;  ///< per group: its batch
};

// ---------------------------------------------------------------------------------------------
/// θ ↦ u_k = [vec Re U_k; vec Im U_k] (+ γ) with U_k[:, b] = Θ_b a_kb, a_kb = lift_b β_kb.
class FrequencyMap final : public CoordinateMap {
 public:
  explicit FrequencyMap(const FrequencyLmiProblem& p) : p_(p) {
    r_ = p.nu + p.ny;
    q_ = p.ny;
    gamma_ = p.minimize_gamma;
    int off = 0;
    for (int b = 0; b < q_; ++b) {
      off_.push_back(off);
      off += r_ * p.column_params[b];
    }
    ntheta_ = off + (gamma_ ? 1 : 0);
    gdim_ = 2 * r_ * q_ + (gamma_ ? 1 : 0);
    int g = 0;
    for (const auto& pt : p.points) {
      first_.push_back(g);
      g += static_cast<int>(pt.samples.size());
    }
    ngroups_ = g;
    build_units();
  }
  int num_shared() const override { return ntheta_; }
  int num_groups() const override { return ngroups_; }
  int group_dim(int) const override { return gdim_; }
  int gamma_coord() const { return 2 * r_ * q_; }

  // forward and adjoint use a_kb = lift_{p,b} β_kb: Θ_b a_kb = (Θ_b lift_{p,b}) β_kb, with the
  // small r × e products T_pb = Θ_b lift_{p,b} formed once per call, and the basis values β_kb
  // of a class of points (the same for all of them) read once per chunk of frequencies for all
  // its points, 8 frequencies at a time in SIMD lanes (the groups' vectors go in and out by 8 × 8
  // transposes). Before session 17 they streamed the K_p × d_b values a_kb of every point (4.7 MB
  // at the paper's size) in every call, through Eigen GEMMs of 6-row operands: ~10 % of a step.
  void forward(const Eigen::VectorXd& x, bool, std::vector<Eigen::VectorXd>& u, int threads) const override {
    using lanes::V;
    constexpr int L = lanes::kLanes;
    u.resize(ngroups_);
    std::vector<double> tt;
    lift_params(x, tt);
    detail::parallel_for(static_cast<int>(chunks_.size()), threads, [&](int c, int) {
      const Chunk& ch = chunks_[c];
      thread_local std::vector<V> out;
      out.resize(static_cast<size_t>(gdim_));
      for (int pi : chunk_points(c))
        for (int k0 = ch.k0; k0 < ch.k1; k0 += L) {
          const int count = std::min(L, ch.k1 - k0);
          forward_point(pi, k0, tt, out.data());
          if (gamma_) out[gamma_coord()] = lanes::splat(x(ntheta_ - 1));
          double* dst[L];
          for (int l = 0; l < count; ++l) {
            Eigen::VectorXd& uk = u[first_[pi] + k0 + l];
            uk.resize(gdim_);
            dst[l] = uk.data();
          }
          batch::scatter_rows(gdim_, dst, count, [&](int row) -> const V& { return out[static_cast<size_t>(row)]; });
        }
    });
  }
  /// forward in two steps, so that a pass that works on lanes (the fused Newton assembly's
  /// residual, the back substitutions) can form the batches' u itself: tt = T_pb per point and
  /// column (r × e each, at point pi's tsize_ doubles), then the lanes' u at frequencies k0 … k0 + 7
  /// of point pi (out: rows i + r b, rq + i + r b; lanes past the point's last frequency repeat it).
  void lift_params(const Eigen::VectorXd& x, std::vector<double>& tt) const {
    const int np = static_cast<int>(p_.points.size());
    tt.resize(static_cast<size_t>(np) * tsize_);
    for (int pi = 0; pi < np; ++pi)
      for (int b = 0; b < q_; ++b) {
        const Eigen::Map<const Eigen::MatrixXd> Th(x.data() + off_[b], r_, p_.column_params[b]);
        Eigen::Map<Eigen::MatrixXd>(tt.data() + pi * tsize_ + toff_[b], r_, p_.points[pi].lift[b].cols()).noalias() =
            Th * p_.points[pi].lift[b];
      }
  }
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
  void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const override {
    constexpr int L = lanes::kLanes;
    adjoint_lanes(
        [&](int pi, int k0, lanes::V* gv) {
          const int count = std::min(L, static_cast<int>(p_.points[pi].samples.size()) - k0);
          const double* src[L];
          for (int l = 0; l < L; ++l) src[l] = gu[first_[pi] + k0 + std::min(l, count - 1)].data();
          batch::gather_rows(gdim_, src, [&](int row) -> lanes::V& { return gv[row]; });
        },
        g, threads);
  }
  /// The adjoint of the groups' parts that src(pi, k0, gv) forms in lanes (gdim_ rows; adjoint
  /// gathers them from the groups' vectors, the corrector's right-hand side forms them from the
  /// lanes the predictor kept).
  void adjoint_lanes(const std::function<void(int, int, lanes::V*)>& src, Eigen::VectorXd& g, int threads) const {
    using lanes::V;
    constexpr int L = lanes::kLanes;
    const int nc = static_cast<int>(chunks_.size());
    std::vector<double> gt(partials_size(), 0.0), ggam(static_cast<size_t>(nc), 0.0);
    detail::parallel_for(nc, threads, [&](int c, int) {
      const Chunk& ch = chunks_[c];
      thread_local std::vector<V> in, acc;
      in.resize(static_cast<size_t>(gdim_));
      acc.resize(static_cast<size_t>(tsize_));
      for (int pi : chunk_points(c)) {
        std::fill(acc.begin(), acc.end(), V{});
        V gam{};
        for (int k0 = ch.k0; k0 < ch.k1; k0 += L) {
          const int count = std::min(L, ch.k1 - k0);
          src(pi, k0, in.data());
          adjoint_batch(c, k0, count, in.data(), acc.data());
          if (gamma_) {
            V gv = in[static_cast<size_t>(gamma_coord())];
            for (int l = count; l < L; ++l) gv[l] = 0;
            gam += gv;
          }
        }
        adjoint_partial(acc.data(), gt.data() + partial_offset(c, pi));
        if (gamma_)
          for (int l = 0; l < L; ++l) ggam[c] += gam[l];
      }
    });
    adjoint_finish(gt, g);
    if (gamma_)
      for (int c = 0; c < nc; ++c) g(ntheta_ - 1) += ggam[c];
  }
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
  void adjoint_finish(const std::vector<double>& gt, Eigen::VectorXd& g) const {
    const int np = static_cast<int>(p_.points.size()), nc = static_cast<int>(chunks_.size());
    g = Eigen::VectorXd::Zero(ntheta_);
    Eigen::MatrixXd G;
    for (int pi = 0; pi < np; ++pi)
      for (int b = 0; b < q_; ++b) {
        const Eigen::Index e = p_.points[pi].lift[b].cols();
        G.setZero(r_, e);
        for (int c = 0; c < nc; ++c)
          if (chunks_[c].cls == point_class_[pi])
            G += Eigen::Map<const Eigen::MatrixXd>(gt.data() + partial_offset(c, pi) + toff_[b], r_, e);
        Eigen::Map<Eigen::MatrixXd>(g.data() + off_[b], r_, p_.column_params[b]).noalias() += G * p_.points[pi].lift[b].transpose();
      }
  }
  void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const override {
    // Pass 1, over (class, frequency chunk): the moment sums Hm of every unit of the class,
    // frequency by frequency. The class's distinct point weights w_d (the units' coefficient
    // columns; 4 for affine LPV) give full weighted sums A_d = Σ_p w_d(p) H_pk, contiguous
    // (vectorised) axpys that read each Hk once; the units copy their entries out of them.
    // Pass 2 (hessian_from_moments), over units: C = Hm Gm per moment pair (moment_product).
    const int nchunks = static_cast<int>(chunks_.size());
    detail::parallel_for(nchunks, threads, [&](int chunk, int) {
      const Chunk& ch = chunks_[chunk];
      const ClassUnits& cl = classes_[ch.cls];
      const Unit& u0 = units_[cl.first];
      const int nd = static_cast<int>(cl.weights.cols());
      const int ld = static_cast<int>(Hu[first_[u0.points[0]]].rows());
      const size_t hsz = static_cast<size_t>(ld) * ld;
      thread_local std::vector<double> acc;
      acc.resize(hsz * nd);
      for (int k = ch.k0; k < ch.k1; ++k) {
        std::fill(acc.begin(), acc.end(), 0.0);
        for (size_t gp = 0; gp < u0.points.size(); ++gp) {
          const double* h = Hu[first_[u0.points[gp]] + k].data();
          for (int d = 0; d < nd; ++d) {
            const double w = cl.weights(static_cast<Eigen::Index>(gp), d);
            double* a = acc.data() + hsz * d;
            for (size_t t = 0; t < hsz; ++t) a[t] += w * h[t];
          }
        }
        store_moments(chunk, k, acc.data(), ld);
      }
    });
    hessian_from_moments(&Hu, H, threads);
  }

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
  void store_moments(int c, int k, const double* a, int ld) const {
    const int rq = r_ * q_;
    const size_t hsz = static_cast<size_t>(ld) * ld;
    const ClassUnits& cl = classes_[chunks_[c].cls];
    for (int ui = 0; ui < cl.count; ++ui) {
      const Unit& un = units_[cl.first + ui];
      for (size_t mn = 0; mn < un.Hm.size(); ++mn) {
        if (un.same_as[mn] != static_cast<int>(mn)) continue;
        const double* ad = a + hsz * static_cast<size_t>(un.weight_col[mn]);
        for (int ss = 0; ss < 4; ++ss) {
          const int s = ss / 2, s2 = ss % 2;
          double* out = un.Hm[mn].col(4 * k + ss).data();
          for (int i2 = 0; i2 < r_; ++i2) {
            const double* src = ad + (s * rq + r_ * un.b) + static_cast<size_t>(ld) * (s2 * rq + i2 + r_ * un.b2);
            if (r_ == 6)  // (3×3 plants: an inline copy; std::copy_n called memmove for 48 bytes, ~3 % of a step)
              Eigen::Map<Eigen::Matrix<double, 6, 1>>(out + r_ * i2) = Eigen::Map<const Eigen::Matrix<double, 6, 1>>(src);
            else
              std::copy_n(src, r_, out + r_ * i2);
          }
        }
      }
    }
  }

  /// H from the units' moment sums (store_moments for every chunk and frequency); Hu is needed
  /// only for the γ row of min-γ problems.
  void hessian_from_moments(const std::vector<Eigen::MatrixXd>* Hu, Eigen::MatrixXd& H, int threads) const {
    const int rq = r_ * q_;
    const int nunits = static_cast<int>(units_.size());
    const int np = static_cast<int>(p_.points.size());
    std::vector<Eigen::VectorXd> gam(gamma_ ? np : 0);
    detail::parallel_for(nunits + (gamma_ ? np : 0), threads, [&](int unit, int) {
      if (unit >= nunits) {
        const int pi = unit - nunits;
        const int K = static_cast<int>(p_.points[pi].samples.size());
        Eigen::VectorXd row = Eigen::VectorXd::Zero(ntheta_);  // Σ_k Hk[γ, ·] P_k
        for (int b = 0; b < q_; ++b) {
          const int d = p_.column_params[b];
          Eigen::MatrixXd Gre(r_, K), Gim(r_, K);
          for (int k = 0; k < K; ++k)
            for (int i = 0; i < r_; ++i) {
              Gre(i, k) = (*Hu)[first_[pi] + k](gamma_coord(), i + r_ * b);
              Gim(i, k) = (*Hu)[first_[pi] + k](gamma_coord(), rq + i + r_ * b);
            }
          Eigen::Map<Eigen::MatrixXd> T(row.data() + off_[b], r_, d);
          const BasisValues& bv = basis_[point_class_[static_cast<size_t>(pi)]];  // Re a_kb = lift Re β_kb
          T.noalias() += (Gre * bv.re[b].topRows(K) + Gim * bv.im[b].topRows(K)) * p_.points[pi].lift[b].transpose();
        }
        for (int k = 0; k < K; ++k) row(ntheta_ - 1) += (*Hu)[first_[pi] + k](gamma_coord(), gamma_coord());
        gam[pi] = row;
        return;
      }
      const Unit& un = units_[unit];
      for (size_t mn = 0; mn < un.C.size(); ++mn)
        if (un.same_as[mn] == static_cast<int>(mn)) moment_product(un, un.Hm[mn], un.C[mn]);  // (i,i') × (c,c')
      // The unit's blocks D(i, i2) = Σ_mn Λ1_m C_mn(i, i2) Λ2_n^T (d1 × d2 each), side by side in un.D.
      const int e1 = static_cast<int>(un.Lam1[0].cols()), e2 = static_cast<int>(un.Lam2[0].cols());
      const int d1 = static_cast<int>(un.Lam1[0].rows()), d2 = static_cast<int>(un.Lam2[0].rows());
      const int n2 = static_cast<int>(un.Lam2.size());
      un.D.setZero(d1, d2 * r_ * r_);
      Eigen::MatrixXd T;
      for (int i2 = 0; i2 < r_; ++i2)
        for (int i = 0; i < r_; ++i) {
          auto D = un.D.middleCols(d2 * (i + r_ * i2), d2);
          for (int mn = 0; mn < static_cast<int>(un.C.size()); ++mn) {
            const Eigen::MatrixXd& Cu = un.C[un.same_as[mn]];
            const Eigen::Map<const Eigen::MatrixXd, 0, Eigen::InnerStride<>> Cm(Cu.data() + i + r_ * i2, e1, e2,
                                                                              Eigen::InnerStride<>(Cu.rows()));
            T.noalias() = un.Lam1[mn / n2] * Cm;
            D.noalias() += T * un.Lam2[mn % n2].transpose();  // d1 × d2
          }
        }
    });
    H = Eigen::MatrixXd::Zero(ntheta_, ntheta_);
    for (int unit = 0; unit < nunits; ++unit) {  // (in unit order: units of several classes share entries)
      const Unit& un = units_[unit];
      const int d1 = static_cast<int>(un.Lam1[0].rows()), d2 = static_cast<int>(un.Lam2[0].rows());
      for (int i2 = 0; i2 < r_; ++i2)
        for (int i = 0; i < r_; ++i) {
          const auto D = un.D.middleCols(d2 * (i + r_ * i2), d2);
          for (int c2 = 0; c2 < d2; ++c2)
            for (int c = 0; c < d1; ++c) {
              const int ta = off_[un.b] + i + r_ * c, tb = off_[un.b2] + i2 + r_ * c2;
              H(ta, tb) += D(c, c2);
              if (un.b != un.b2) H(tb, ta) += D(c, c2);
            }
        }
    }
    if (gamma_) {
      for (int pi = 0; pi < np; ++pi) {
        H.row(ntheta_ - 1) += gam[pi].transpose();
        H.col(ntheta_ - 1).head(ntheta_ - 1) += gam[pi].head(ntheta_ - 1);
      }
    }
  }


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
  /// GEMM and register tiles (Eigen's GEMM ran at ~22 GFMA/s on these 36 × 2000 × 49 shapes).
  /// Other sizes use the GEMM.
  void moment_product(const Unit& un, const Eigen::MatrixXd& Hm, Eigen::MatrixXd& C) const {
    const int e1 = un.e1, e2 = un.e2;
    if (un.b1s.empty()) {
      C.noalias() = Hm * un.Gm;
      return;
    }
    const int rr = static_cast<int>(Hm.rows()), K = static_cast<int>(Hm.cols()) / 4;
    thread_local std::vector<lanes::V> acc;
    acc.assign(static_cast<size_t>(rr) * static_cast<size_t>(e1), lanes::V{});
    dispatch_e1(e1, [&](auto e1c) {
      constexpr int E1 = decltype(e1c)::value;
      constexpr int kTile = 3, kFreqs = 32;  // rows per register tile (3 × E1 ≤ 24 accumulators); frequencies per L1 block
      for (int k0 = 0; k0 < K; k0 += kFreqs) {
        const int k1 = std::min(K, k0 + kFreqs);
        int i0 = 0;
        for (; i0 + kTile <= rr; i0 += kTile) moment_tile<kTile, E1>(Hm.data(), rr, i0, k0, k1, un.b1s.data(), un.b2v.data(), acc.data());
        for (; i0 < rr; ++i0) moment_tile<1, E1>(Hm.data(), rr, i0, k0, k1, un.b1s.data(), un.b2v.data(), acc.data());
      }
    });
    C.resize(rr, e1 * e2);
    for (int c2 = 0; c2 < e2; ++c2)
      for (int c = 0; c < e1; ++c)
        for (int i = 0; i < rr; ++i) C(i, c + e1 * c2) = acc[static_cast<size_t>(i) * static_cast<size_t>(e1) + static_cast<size_t>(c)][c2];
  }
  template <int TI, int E1>
  static void moment_tile(const double* hm, int rr, int i0, int k0, int k1, const double* b1s, const lanes::V* b2v, lanes::V* acc) {
    using V = lanes::V;
    V a[TI][E1];
    for (int t = 0; t < TI; ++t)
      for (int c = 0; c < E1; ++c) a[t][c] = acc[(i0 + t) * E1 + c];
    for (int k = k0; k < k1; ++k) {
      const V u0 = b2v[2 * k], u1 = b2v[2 * k + 1];
      for (int s = 0; s < 2; ++s) {
        const double* h = hm + static_cast<size_t>(4 * k + 2 * s) * static_cast<size_t>(rr) + i0;
        V t[TI];
        for (int q = 0; q < TI; ++q) t[q] = lanes::splat(h[q]) * u0 + lanes::splat(h[rr + q]) * u1;
        const double* bb = b1s + (2 * k + s) * E1;
        for (int c = 0; c < E1; ++c) {
          const V bc = lanes::splat(bb[c]);
          for (int q = 0; q < TI; ++q) a[q][c] += bc * t[q];
        }
      }
    }
    for (int t = 0; t < TI; ++t)
      for (int c = 0; c < E1; ++c) acc[(i0 + t) * E1 + c] = a[t][c];
  }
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
  void lift_basis(const std::vector<int>& pts, int b, std::vector<Eigen::MatrixXd>& Lam, Eigen::MatrixXd& w) const {
    const Eigen::MatrixXd& L0 = p_.points[pts[0]].lift[b];
    Eigen::MatrixXd V(L0.size(), static_cast<Eigen::Index>(pts.size()));
    for (size_t j = 0; j < pts.size(); ++j) V.col(j) = p_.points[pts[j]].lift[b].reshaped();
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(V, Eigen::ComputeThinU | Eigen::ComputeThinV);
    const Eigen::VectorXd& sv = svd.singularValues();
    int rank = 0;
    while (rank < sv.size() && sv(rank) > 1e-13 * std::max(1.0, sv(0))) ++rank;
    rank = std::max(rank, 1);
    Lam.clear();
    for (int m = 0; m < rank; ++m)
      Lam.push_back((svd.matrixU().col(m) * sv(m)).reshaped(L0.rows(), L0.cols()));
    w = svd.matrixV().leftCols(rank);
  }
  void build_units() {
    // Points with the same number of samples and identical basis values share units.
    std::vector<std::vector<int>> classes;
    for (int pi = 0; pi < static_cast<int>(p_.points.size()); ++pi) {
      bool placed = false;
      for (auto& cl : classes) {
        const auto& a = p_.points[cl[0]];
        const auto& c = p_.points[pi];
        bool same = a.samples.size() == c.samples.size();
        for (int b = 0; same && b < q_; ++b)
          same = a.basis[b].rows() == c.basis[b].rows() && a.basis[b].cols() == c.basis[b].cols() &&
                 a.basis[b] == c.basis[b] && a.lift[b].rows() == c.lift[b].rows() &&
                 a.lift[b].cols() == c.lift[b].cols();
        if (same) {
          cl.push_back(pi);
          placed = true;
          break;
        }
      }
      if (!placed) classes.push_back({pi});
    }
    toff_.clear();
    tsize_ = 0;
    for (int b = 0; b < q_; ++b) {
      int e = 0;  // (the largest e_b of the points: a point's T_pb are stored with this stride)
      for (const auto& pt : p_.points) e = std::max(e, static_cast<int>(pt.basis[b].cols()));
      toff_.push_back(tsize_);
      tsize_ += e * r_;
    }
    point_class_.assign(p_.points.size(), 0);
    for (const auto& cl : classes) {
      const int cls = static_cast<int>(classes_.size());
      for (int pi : cl) point_class_[static_cast<size_t>(pi)] = cls;
      classes_.push_back({static_cast<int>(units_.size()), 0, {}});
      BasisValues bv;
      for (int b = 0; b < q_; ++b) {
        const Eigen::MatrixXcd& B = p_.points[cl[0]].basis[b];
        const Eigen::Index K = B.rows(), Kp = (K + lanes::kLanes - 1) / lanes::kLanes * lanes::kLanes;
        Eigen::MatrixXd re(Kp, B.cols()), im(Kp, B.cols());
        for (Eigen::Index k = 0; k < Kp; ++k) {
          const Eigen::Index ks = std::min(k, K - 1);
          re.row(k) = B.row(ks).real();
          im.row(k) = B.row(ks).imag();
        }
        bv.re.push_back(std::move(re));
        bv.im.push_back(std::move(im));
      }
      basis_.push_back(std::move(bv));
      const int Kc = static_cast<int>(p_.points[cl[0]].samples.size());
      constexpr int kFrequencies = 32;  // per chunk (fixed: the decomposition does not depend on threads)
      for (int k0 = 0; k0 < Kc; k0 += kFrequencies) chunks_.push_back({cls, k0, std::min(Kc, k0 + kFrequencies)});
      std::vector<std::vector<Eigen::MatrixXd>> lam(q_);
      std::vector<Eigen::MatrixXd> wts(q_);
      for (int b = 0; b < q_; ++b) lift_basis(cl, b, lam[b], wts[b]);
      std::vector<Eigen::VectorXd> distinct;  // the class's distinct point weights
      for (int b = 0; b < q_; ++b)
        for (int b2 = b; b2 < q_; ++b2) {
          Unit un;
          un.b = b;
          un.b2 = b2;
          un.points = cl;
          un.Lam1 = lam[b];
          un.Lam2 = lam[b2];
          const Eigen::MatrixXd& w1 = wts[b];
          const Eigen::MatrixXd& w2 = wts[b2];
          const int n1 = static_cast<int>(un.Lam1.size()), n2 = static_cast<int>(un.Lam2.size());
          for (int m = 0; m < n1; ++m)  // moment pair (m, n): its point weights w_pm w'_pn, stored once per class
            for (int n = 0; n < n2; ++n) {
              const Eigen::VectorXd w = w1.col(m).cwiseProduct(w2.col(n));
              size_t d = 0;
              while (d < distinct.size() && distinct[d] != w) ++d;
              if (d == distinct.size()) distinct.push_back(w);
              un.weight_col.push_back(static_cast<int>(d));
            }
          const auto& pt = p_.points[cl[0]];
          const Eigen::MatrixXcd& B1 = pt.basis[b];
          const Eigen::MatrixXcd& B2 = pt.basis[b2];
          const int K = static_cast<int>(pt.samples.size());
          const int e1 = static_cast<int>(B1.cols()), e2 = static_cast<int>(B2.cols());
          un.e1 = e1;
          un.e2 = e2;
          if (e1 <= lanes::kLanes && e2 <= lanes::kLanes) {
            un.b1s.resize(static_cast<size_t>(2 * K * e1));
            un.b2v.assign(static_cast<size_t>(2 * K), lanes::V{});
            for (int k = 0; k < K; ++k)
              for (int s = 0; s < 2; ++s) {
                for (int c = 0; c < e1; ++c) un.b1s[static_cast<size_t>((2 * k + s) * e1 + c)] = s == 0 ? B1(k, c).real() : B1(k, c).imag();
                for (int c2 = 0; c2 < e2; ++c2) un.b2v[static_cast<size_t>(2 * k + s)][c2] = s == 0 ? B2(k, c2).real() : B2(k, c2).imag();
              }
          } else {  // (the GEMM's operand, only for the shapes moment_product does not tile)
            un.Gm.resize(4 * K, e1 * e2);
            for (int k = 0; k < K; ++k)
              for (int s = 0; s < 2; ++s)
                for (int s2 = 0; s2 < 2; ++s2)
                  for (int c2 = 0; c2 < e2; ++c2) {
                    const double v2 = s2 == 0 ? B2(k, c2).real() : B2(k, c2).imag();
                    for (int c = 0; c < e1; ++c) {
                      const double v1 = s == 0 ? B1(k, c).real() : B1(k, c).imag();
                      un.Gm(4 * k + 2 * s + s2, c + e1 * c2) = v1 * v2;
                    }
                  }
          }
          un.Hm.resize(n1 * n2);
          un.C.resize(n1 * n2);
          for (int mn = 0; mn < n1 * n2; ++mn) {
            int first = 0;
            while (un.weight_col[first] != un.weight_col[mn]) ++first;
            un.same_as.push_back(first);
            if (first == mn) un.Hm[mn].resize(r_ * r_, 4 * K);  // transposed: contiguous writes
          }
          units_.push_back(std::move(un));
          ++classes_.back().count;
        }
      ClassUnits& cu = classes_.back();
      cu.weights.resize(static_cast<Eigen::Index>(cl.size()), static_cast<Eigen::Index>(distinct.size()));
      for (size_t d = 0; d < distinct.size(); ++d) cu.weights.col(static_cast<Eigen::Index>(d)) = distinct[d];
    }
  }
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
  NullSpaceMap(const CoordinateMap& inner, Eigen::MatrixXd N, Eigen::VectorXd xp)
      : in_(inner), N_(std::move(N)), xp_(std::move(xp)) {
    // N's unit columns (parameters no equality touches keep their coordinate: a column e_i) and
    // the rest, with the rows where the rest is nonzero.
    std::vector<char> row_used(static_cast<size_t>(N_.rows()), 0);
    for (Eigen::Index c = 0; c < N_.cols(); ++c) {
      Eigen::Index nz = 0, at = -1;
      for (Eigen::Index r = 0; r < N_.rows(); ++r)
        if (N_(r, c) != 0) {
          ++nz;
          at = r;
        }
      if (nz == 1 && N_(at, c) == 1.0) {
        unit_cols_.push_back(static_cast<int>(c));
        unit_rows_.push_back(static_cast<int>(at));
      } else {
        dense_cols_.push_back(static_cast<int>(c));
        for (Eigen::Index r = 0; r < N_.rows(); ++r)
          if (N_(r, c) != 0) row_used[static_cast<size_t>(r)] = 1;
      }
    }
    for (Eigen::Index r = 0; r < N_.rows(); ++r)
      if (row_used[static_cast<size_t>(r)]) dense_rows_.push_back(static_cast<int>(r));
    Nd_ = N_(dense_rows_, dense_cols_);
  }
  int num_shared() const override { return static_cast<int>(N_.cols()); }
  int num_groups() const override { return in_.num_groups(); }
  int group_dim(int g) const override { return in_.group_dim(g); }
  void forward(const Eigen::VectorXd& z, bool with_offset, std::vector<Eigen::VectorXd>& u,
               int threads) const override {
    Eigen::VectorXd x;
    shared_forward(z, with_offset, x);
    in_.forward(x, with_offset, u, threads);
  }
  /// x = N z (+ x_p): the inner map's parameters.
  void shared_forward(const Eigen::VectorXd& z, bool with_offset, Eigen::VectorXd& x) const {
    x = N_ * z;
    if (with_offset) x += xp_;
  }
  void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const override {
    Eigen::VectorXd gx;
    in_.adjoint(gu, gx, threads);
    shared_adjoint(gx, g);
  }
  /// g = N^T gx (the inner map's adjoint gx to the null-space coordinates).
  void shared_adjoint(const Eigen::VectorXd& gx, Eigen::VectorXd& g) const { g = N_.transpose() * gx; }
  void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const override {
    Eigen::MatrixXd Hx;
    in_.hessian(Hu, Hx, threads);
    reduce(Hx, H, threads);
  }
  /// H = N^T Hx N: the inner map's Hessian in the null-space coordinates. N's unit columns select
  /// rows and columns of Hx; only its other columns (Nd_, on the rows they touch) enter products:
  /// at the paper's size 126 of 234 rows and 108 of 216 columns, 6.1 instead of 22.7 M
  /// multiply-adds (session 17). Both by fixed column blocks in parallel: the same
  /// sums for any thread count.
  void reduce(const Eigen::MatrixXd& Hx, Eigen::MatrixXd& H, int threads) const {
    const Eigen::Index n = N_.cols(), nd = static_cast<Eigen::Index>(dense_cols_.size());
    constexpr int kParts = 8;
    Eigen::MatrixXd HN(Hx.rows(), n);  // Hx N
    H.resize(n, n);
    const Eigen::MatrixXd HxS = Hx(Eigen::all, dense_rows_);
    for (size_t t = 0; t < unit_cols_.size(); ++t) HN.col(unit_cols_[t]) = Hx.col(unit_rows_[t]);
    Eigen::MatrixXd HNd(Hx.rows(), nd), NdHN(nd, n);
    const Eigen::Index w = (std::max(nd, n) + kParts - 1) / kParts;
    detail::parallel_for(kParts, threads, [&](int part, int) {
      const Eigen::Index c0 = std::min<Eigen::Index>(nd, part * w), c1 = std::min<Eigen::Index>(nd, c0 + w);
      if (c1 > c0) HNd.middleCols(c0, c1 - c0).noalias() = HxS * Nd_.middleCols(c0, c1 - c0);
    });
    for (Eigen::Index t = 0; t < nd; ++t) HN.col(dense_cols_[t]) = HNd.col(t);
    const Eigen::MatrixXd HNS = HN(dense_rows_, Eigen::all);
    detail::parallel_for(kParts, threads, [&](int part, int) {
      const Eigen::Index c0 = std::min<Eigen::Index>(n, part * w), c1 = std::min<Eigen::Index>(n, c0 + w);
      if (c1 > c0) NdHN.middleCols(c0, c1 - c0).noalias() = Nd_.transpose() * HNS.middleCols(c0, c1 - c0);
    });
    for (size_t t = 0; t < unit_cols_.size(); ++t) H.row(unit_cols_[t]) = HN.row(unit_rows_[t]);
    for (Eigen::Index t = 0; t < nd; ++t) H.row(dense_cols_[t]) = NdHN.row(t);
  }

 private:
  const CoordinateMap& in_;
  Eigen::MatrixXd N_;
  Eigen::VectorXd xp_;
  std::vector<int> unit_cols_, unit_rows_;  ///< N's columns e_i (column, i)
  std::vector<int> dense_cols_, dense_rows_;  ///< N's other columns, and the rows where they are nonzero
  Eigen::MatrixXd Nd_;                      ///< N(dense_rows_, dense_cols_)
};

/// Null space of the equalities (with γ appended when present).
void nullspace(const FrequencyLmiProblem& p, int ntheta, Eigen::MatrixXd& N, Eigen::VectorXd& xp) {
  const int neq = static_cast<int>(p.A_eq.rows());
  if (neq == 0) {
    N = Eigen::MatrixXd::Identity(ntheta, ntheta);
    xp = Eigen::VectorXd::Zero(ntheta);
    return;
  }
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(neq, ntheta);
  A.leftCols(p.A_eq.cols()) = p.A_eq;
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(A.transpose());
  qr.setThreshold(1e-12);
  const int rank = static_cast<int>(qr.rank());
  const Eigen::MatrixXd Q = qr.householderQ() * Eigen::MatrixXd::Identity(ntheta, ntheta);
  N = Q.rightCols(ntheta - rank);
  Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd> cod(A);
  xp = cod.solve(p.b_eq);
  const double res = (A * xp - p.b_eq).norm();
  if (res > 1e-9 * (1 + p.b_eq.norm()))
    throw_invalid("b_eq", "equalities are inconsistent (least-squares residual " + format_number(res) + ")");
}

struct Built {
  std::unique_ptr<FrequencyMap> map;
  std::unique_ptr<NullSpaceMap> reduced;
  std::vector<std::unique_ptr<FrequencyBlock>> blocks;
  std::vector<cd> f0;  ///< the blocks' constant terms, one allocation
  std::map<std::pair<int, int>, std::unique_ptr<const batch::Extras>> extras;  ///< per (kind, nz), shared by the blocks
  std::unique_ptr<FrequencyKernels> kernels;
  /// The fused Newton assembly's batches: per chunk of the map, per 8 frequencies, one lane set
  /// per operating point of the chunk's class, and their shape code.
  struct FusedBatch {
    int k0 = 0, code = 0;
    std::vector<FrequencyKernels::LaneSet> sets;
  };
  std::vector<std::vector<FusedBatch>> fused;
  mutable std::vector<double> partials, partials_rhs;  ///< the fused pass's adjoint partials (FrequencyMap::partial_offset)
  mutable std::vector<double> lifted;                  ///< its forward's T_pb (FrequencyMap::lift_params)
  std::vector<double> lifted_dx;                       ///< the direction's T_pb (CoreProblem::forward_direction)
  detail::CoreProblem<cd> core;
  Eigen::MatrixXd N;
  Eigen::VectorXd xp, c_theta;
};

/// The fused Newton assembly (schur and the map's moment pass in one, without the group
/// matrices) where every batch of it has a compiled shape; none otherwise.
void plan_fused(Built& B) {
  const FrequencyMap& map = *B.map;
  const FrequencyKernels& kern = *B.kernels;
  constexpr int kB = FrequencyKernels::kBatch;
  B.fused.assign(static_cast<size_t>(map.num_chunks()), {});
  for (int c = 0; c < map.num_chunks(); ++c)
    for (int k0 = map.chunk_k0(c); k0 < map.chunk_k1(c); k0 += kB) {
      Built::FusedBatch fb;
      fb.k0 = k0;
      const int count = std::min(kB, map.chunk_k1(c) - k0);
      for (int pt : map.chunk_points(c)) fb.sets.push_back(FrequencyKernels::consecutive(map.first_group(pt) + k0, count));
      fb.code = kern.shape_of(fb.sets);
      bool stored = fb.code != 0;
      for (const FrequencyKernels::LaneSet& ls : fb.sets) stored = stored && kern.stored_batch(ls, fb.code);
      if (!stored) {
        B.fused.clear();
        return;
      }
      B.fused[static_cast<size_t>(c)].push_back(std::move(fb));
    }
  Built* bp = &B;
  if (kern.on_points()) {  // the back substitutions form du from dx in lanes
    B.kernels->set_direction_map([bp](int pi, int k0, lanes::V* out) { bp->map->forward_point(pi, k0, bp->lifted_dx, out); });
    B.core.corrector_rhs = [bp](double target, Eigen::VectorXd& rhs, int threads) {
      Eigen::VectorXd gx;
      bp->map->adjoint_lanes([bp, target](int pi, int k0, lanes::V* gv) { bp->kernels->corrector_lanes(pi, k0, target, gv); }, gx,
                             threads);
      bp->reduced->shared_adjoint(gx, rhs);
    };
    B.core.forward_direction = [bp](const Eigen::VectorXd& dz) {
      Eigen::VectorXd theta;
      bp->reduced->shared_forward(dz, false, theta);
      bp->map->lift_params(theta, bp->lifted_dx);
    };
  }
  B.core.assemble = [bp](detail::Workspace<cd>& ws, std::vector<char>& hll_ok, Eigen::MatrixXd& M, int threads,
                         const std::function<bool()>& poll, bool norms, const detail::FusedResidual* residual) {
    const Built& b = *bp;
    const FrequencyMap& fm = *b.map;
    std::atomic<bool> stop{false};
    // With the residual, its u comes from x in lanes, and its 𝒜_u*(Z) and predictor lanes go
    // straight into the map's adjoint (per chunk and point, in ascending frequencies: adjoint()'s
    // sums, bit for bit).
    const bool fused = !norms && residual;
    if (fused) {
      b.partials.assign(fm.partials_size(), 0.0);
      b.partials_rhs.assign(fm.partials_size(), 0.0);
      Eigen::VectorXd theta;
      b.reduced->shared_forward(*residual->x, true, theta);
      fm.lift_params(theta, b.lifted);
    }
    detail::parallel_for(static_cast<int>(b.fused.size()), threads, [&](int c, int) {
      if (stop.load(std::memory_order_relaxed) || !poll()) {
        stop.store(true);
        return;
      }
      const std::vector<int>& pts = fm.chunk_points(c);
      const size_t T = static_cast<size_t>(fm.partial_lanes());
      thread_local std::vector<lanes::V> acc;  // per point of the chunk: 𝒜*(Z)'s, then the predictor's
      if (fused) acc.assign(2 * pts.size() * T, lanes::V{});
      for (const Built::FusedBatch& fb : b.fused[static_cast<size_t>(c)])
        b.kernels->weighted_schur(ws, fb.code, fb.sets, fm.chunk_weights(c), hll_ok, norms,
                                  [&](int l, auto&& get) { fm.store_moments(c, fb.k0 + l, get); }, norms ? nullptr : residual,
                                  [&](size_t i, const lanes::V* gv, int count) { fm.adjoint_batch(c, fb.k0, count, gv, acc.data() + i * T); },
                                  [&](size_t i, lanes::V* uv) { fm.forward_point(pts[i], fb.k0, b.lifted, uv); });
      if (fused)
        for (size_t i = 0; i < pts.size(); ++i) {
          fm.adjoint_partial(acc.data() + i * T, b.partials.data() + fm.partial_offset(c, pts[i]));
          fm.adjoint_partial(acc.data() + (pts.size() + i) * T, b.partials_rhs.data() + fm.partial_offset(c, pts[i]));
        }
    });
    if (stop.load()) {  // the core sees the cancellation; M stays sized for its reads
      M.setZero(b.N.cols(), b.N.cols());
      return;
    }
    if (fused) {
      Eigen::VectorXd gx;
      fm.adjoint_finish(b.partials, gx);
      b.reduced->shared_adjoint(gx, *residual->gradient);
      fm.adjoint_finish(b.partials_rhs, gx);
      b.reduced->shared_adjoint(gx, *residual->predictor_rhs);
    }
    Eigen::MatrixXd Hx;
    fm.hessian_from_moments(nullptr, Hx, threads);
    b.reduced->reduce(Hx, M, threads);
  };
}

void build(const FrequencyLmiProblem& p, Built& B, bool batched = false, int threads = 1,
           detail::LaneBuffer* kernel_data = nullptr) {
  B.map = std::make_unique<FrequencyMap>(p);
  const int ntheta = B.map->num_shared();
  const int r = p.nu + p.ny, q = p.ny;
  // The block numbering (serial: each block's source, shared extras and place in B.f0), then
  // the blocks themselves (in parallel over the points).
  struct Source {
    const LmiBlock* lb;
    const batch::Extras* extras;
    size_t f0;
  };
  std::vector<Source> src;
  std::vector<int> point_block;  // each point's first block, then the number of blocks
  size_t f0_size = 0;
  for (const auto& pt : p.points) {
    point_block.push_back(static_cast<int>(src.size()));
    for (const auto& sample : pt.samples) {
      std::vector<int> ids;
      for (const LmiBlock& lb : sample) {
        if (p.minimize_gamma && lb.kind == LmiKind::H2) continue;
        auto& ex = B.extras[{static_cast<int>(lb.kind), lb.nz}];
        if (!ex) ex = FrequencyBlock::make_extras(lb.kind, lb.nz, p.minimize_gamma);
        ids.push_back(static_cast<int>(src.size()));
        src.push_back({&lb, ex.get(), f0_size});
        f0_size += static_cast<size_t>(lb.F0.size());
      }
      B.core.group_blocks.push_back(std::move(ids));
    }
  }
  point_block.push_back(static_cast<int>(src.size()));
  B.blocks.resize(src.size());
  B.f0.resize(f0_size);
  detail::parallel_for(static_cast<int>(p.points.size()), threads, [&](int pi, int) {
    for (int j = point_block[static_cast<size_t>(pi)]; j < point_block[static_cast<size_t>(pi) + 1]; ++j) {
      const Source& s = src[static_cast<size_t>(j)];
      B.blocks[static_cast<size_t>(j)] = std::make_unique<FrequencyBlock>(*s.lb, r, q, p.minimize_gamma, B.map->gamma_coord(),
                                                                          *s.extras, B.f0.data() + s.f0);
    }
  });
  B.core.blocks.reserve(B.blocks.size());
  for (const auto& blk : B.blocks) B.core.blocks.push_back(blk.get());
  if (batched) {
    std::vector<int> point_first;
    for (int pt = 0; pt < static_cast<int>(p.points.size()); ++pt) point_first.push_back(B.map->first_group(pt));
    B.kernels = std::make_unique<FrequencyKernels>(B.blocks, B.core.group_blocks, point_first, kernel_data, threads);
    B.core.batch = B.kernels.get();
    B.core.batch_starts = B.kernels->batch_starts();
  }
  nullspace(p, ntheta, B.N, B.xp);
  if (batched && !B.map->has_gamma()) plan_fused(B);
  B.c_theta = Eigen::VectorXd::Zero(ntheta);
  if (p.minimize_gamma) B.c_theta(ntheta - 1) = 1.0;
  B.reduced = std::make_unique<NullSpaceMap>(*B.map, B.N, B.xp);
  B.core.map = B.reduced.get();
  B.core.c = B.N.transpose() * B.c_theta;
  B.core.offset = B.c_theta.dot(B.xp);
}

void check_finite(const Eigen::MatrixXcd& M, const std::string& field) {
  for (Eigen::Index j = 0; j < M.cols(); ++j)
    for (Eigen::Index i = 0; i < M.rows(); ++i)
      if (!std::isfinite(M(i, j).real()) || !std::isfinite(M(i, j).imag()))
        throw_invalid(field, "entry (" + std::to_string(i) + ", " + std::to_string(j) + ") is not finite");
}

}  // namespace

void scale_lmi_block(LmiBlock& blk, double phi_c_norm) {
  const double sc = phi_c_norm > 0 && std::isfinite(phi_c_norm) ? 1.0 / phi_c_norm : 1.0;
  const bool h2 = blk.kind == LmiKind::H2 && blk.weight > 0;
  const double a = h2 ? std::sqrt(blk.weight) : 1.0;
  if (h2) blk.weight = 1.0;
  Eigen::VectorXd dsc(blk.F0.rows());
  dsc.head(blk.nz).setConstant(a);
  dsc.tail(blk.F0.rows() - blk.nz).setConstant(sc);
  blk.K = sc * (dsc.asDiagonal() * blk.K);
  blk.F0 = dsc.asDiagonal() * blk.F0 * dsc.asDiagonal();
}

LmiBlock make_lmi_block(LmiKind kind, const Eigen::MatrixXcd& G11, const Eigen::MatrixXcd& G12,
                        const Eigen::MatrixXcd& G22, const Eigen::MatrixXcd& Phi_c, double weight) {
  const Eigen::Index nz = G11.rows(), ny = G11.cols(), nu = G12.cols();
  if (G12.rows() != nz)
    throw_invalid("G12", "has " + std::to_string(G12.rows()) + " rows, expected " + std::to_string(nz) + " (G11)");
  if (G22.rows() != ny || G22.cols() != nu)
    throw_invalid("G22", "is " + std::to_string(G22.rows()) + "x" + std::to_string(G22.cols()) + ", expected " +
                             std::to_string(ny) + "x" + std::to_string(nu));
  if (Phi_c.rows() != ny || Phi_c.cols() != ny)
    throw_invalid("Phi_c", "is " + std::to_string(Phi_c.rows()) + "x" + std::to_string(Phi_c.cols()) +
                               ", expected " + std::to_string(ny) + "x" + std::to_string(ny));
  LmiBlock b;
  b.kind = kind;
  b.nz = static_cast<int>(nz);
  b.weight = weight;
  b.K.resize(nz + ny, nu + ny);
  b.K.topLeftCorner(nz, nu) = G12 - G11 * G22;
  b.K.topRightCorner(nz, ny) = G11;
  b.K.bottomLeftCorner(ny, nu) = -Phi_c.adjoint() * G22;
  b.K.bottomRightCorner(ny, ny) = Phi_c.adjoint();
  b.F0 = Eigen::MatrixXcd::Zero(nz + ny, nz + ny);
  b.F0.bottomRightCorner(ny, ny) = -Phi_c.adjoint() * Phi_c;
  return b;
}

int num_params(const FrequencyLmiProblem& p) {
  int n = 0;
  for (int d : p.column_params) n += (p.nu + p.ny) * d;
  return n;
}

void validate(const FrequencyLmiProblem& p, int threads) {
  if (p.nu <= 0 || p.ny <= 0)
    throw_invalid("nu/ny", "must be positive, got nu = " + std::to_string(p.nu) + ", ny = " + std::to_string(p.ny));
  if (static_cast<int>(p.column_params.size()) != p.ny)
    throw_invalid("column_params", "has " + std::to_string(p.column_params.size()) + " entries, expected ny = " +
                                       std::to_string(p.ny));
  if (p.points.empty()) throw_invalid("points", "no operating points");
  const int r = p.nu + p.ny;
  auto check_point = [&](size_t pi) {
    const auto& pt = p.points[pi];
    const std::string pf = "points[" + std::to_string(pi) + "]";
    const Eigen::Index K = static_cast<Eigen::Index>(pt.samples.size());
    if (static_cast<int>(pt.basis.size()) != p.ny || static_cast<int>(pt.lift.size()) != p.ny)
      throw_invalid(pf + ".basis/lift", "need one entry per column (ny = " + std::to_string(p.ny) + ")");
    for (int b = 0; b < p.ny; ++b) {
      const std::string bf = pf + ".basis[" + std::to_string(b) + "]";
      if (pt.basis[b].rows() != K)
        throw_invalid(bf, "has " + std::to_string(pt.basis[b].rows()) + " rows, expected " + std::to_string(K) +
                              " (samples)");
      check_finite(pt.basis[b], bf);
      if (pt.lift[b].rows() != p.column_params[b] || pt.lift[b].cols() != pt.basis[b].cols())
        throw_invalid(pf + ".lift[" + std::to_string(b) + "]",
                      "is " + std::to_string(pt.lift[b].rows()) + "x" + std::to_string(pt.lift[b].cols()) +
                          ", expected " + std::to_string(p.column_params[b]) + "x" + std::to_string(pt.basis[b].cols()));
      if (!pt.lift[b].allFinite()) throw_invalid(pf + ".lift[" + std::to_string(b) + "]", "is not finite");
    }
    for (Eigen::Index k = 0; k < K; ++k)
      for (size_t j = 0; j < pt.samples[k].size(); ++j) {
        const LmiBlock& lb = pt.samples[k][j];
        const std::string f = pf + ".samples[" + std::to_string(k) + "][" + std::to_string(j) + "]";
        const int n = lb.nz + p.ny;
        if (lb.nz <= 0) throw_invalid(f + ".nz", "must be positive, got " + std::to_string(lb.nz));
        if (lb.K.rows() != n || lb.K.cols() != r)
          throw_invalid(f + ".K", "is " + std::to_string(lb.K.rows()) + "x" + std::to_string(lb.K.cols()) +
                                      ", expected " + std::to_string(n) + "x" + std::to_string(r));
        if (lb.F0.rows() != n || lb.F0.cols() != n)
          throw_invalid(f + ".F0", "is " + std::to_string(lb.F0.rows()) + "x" + std::to_string(lb.F0.cols()) +
                                       ", expected " + std::to_string(n) + "x" + std::to_string(n));
        check_finite(lb.K, f + ".K");
        check_finite(lb.F0, f + ".F0");
        const double herm = (lb.F0 - lb.F0.adjoint()).norm();
        if (herm > 1e-12 * (1 + lb.F0.norm()))
          throw_invalid(f + ".F0", "is not Hermitian (|F0 - F0^H| = " + format_number(herm) + ")");
        if (!(lb.weight >= 0) || !std::isfinite(lb.weight))
          throw_invalid(f + ".weight", "must be finite and >= 0, got " + format_number(lb.weight));
      }
  };
  // The points in parallel; the first point's error in point order is the one reported.
  std::vector<std::exception_ptr> errors(p.points.size());
  detail::parallel_for(static_cast<int>(p.points.size()), std::max(1, threads), [&](int pi, int) {
    try {
      check_point(static_cast<size_t>(pi));
    } catch (...) {  // (std::invalid_argument naming the field; nothing escapes a worker thread)
      errors[static_cast<size_t>(pi)] = std::current_exception();
    }
  });
  for (const std::exception_ptr& e : errors)
    if (e) std::rethrow_exception(e);
  const int np = num_params(p);
  if (p.A_eq.rows() > 0 && p.A_eq.cols() != np)
    throw_invalid("A_eq", "has " + std::to_string(p.A_eq.cols()) + " columns, expected " + std::to_string(np));
  if (p.b_eq.size() != p.A_eq.rows())
    throw_invalid("b_eq", "has " + std::to_string(p.b_eq.size()) + " entries, expected " + std::to_string(p.A_eq.rows()));
  if (!p.A_eq.allFinite() || !p.b_eq.allFinite()) throw_invalid("A_eq/b_eq", "not finite");
}

Result solve(const FrequencyLmiProblem& p, const Options& options, const WarmStart* warm) {
  validate(p, options.threads);
  Built B;
  build(p, B, options.batched, std::max(1, options.threads),
        options.workspace ? &options.workspace->structured().kernel_data : nullptr);
  WarmStart w;
  const WarmStart* wp = nullptr;
  if (warm && warm->x.size() > 0) {
    Eigen::VectorXd xt = Eigen::VectorXd::Zero(B.map->num_shared());
    if (warm->x.size() != num_params(p) && warm->x.size() != xt.size())
      throw_invalid("warm.x", "has " + std::to_string(warm->x.size()) + " entries, expected " +
                                  std::to_string(num_params(p)));
    xt.head(warm->x.size()) = warm->x;
    w.x = B.N.transpose() * (xt - B.xp);
    if (warm->local.size() == B.core.blocks.size()) w.local = warm->local;
    if (warm->Z.size() == B.core.blocks.size()) w.Z = warm->Z;
    wp = &w;
  }
  detail::Workspace<cd> own;
  Result r = detail::run_ipm(B.core, options, wp, options.workspace ? options.workspace->structured() : own);
  r.x = B.xp + B.N * r.x;
  if (r.snapshot.x.size() > 0) r.snapshot.x = B.xp + B.N * r.snapshot.x;
  if (r.status == Status::Infeasible && !p.minimize_gamma) {
    FrequencyLmiProblem g = p;
    g.minimize_gamma = true;
    const Result rg = solve(g, options);
    if (rg.status == Status::Optimal) r.min_gamma = rg.objective;
    r.message += "; min-gamma phase I: " + to_string(rg.status) + ", gamma* = " + std::to_string(rg.objective);
  }
  return r;
}

std::vector<Eigen::MatrixXcd> controller_factors(const FrequencyLmiProblem& p, const Eigen::VectorXd& x) {
  validate(p);
  FrequencyMap map(p);
  Eigen::VectorXd xt = Eigen::VectorXd::Zero(map.num_shared());
  if (x.size() != num_params(p) && x.size() != xt.size())
    throw_invalid("x", "has " + std::to_string(x.size()) + " entries, expected " + std::to_string(num_params(p)));
  xt.head(x.size()) = x;
  std::vector<Eigen::VectorXd> u;
  map.forward(xt, true, u, 1);
  const int r = p.nu + p.ny, q = p.ny;
  std::vector<Eigen::MatrixXcd> out;
  for (const Eigen::VectorXd& uk : u) {
    Eigen::MatrixXcd U(r, q);
    for (int b = 0; b < q; ++b)
      for (int i = 0; i < r; ++i) U(i, b) = cd(uk(i + r * b), uk(r * q + i + r * b));
    out.push_back(U);
  }
  return out;
}

std::vector<double> scaled_min_eigenvalues(const FrequencyLmiProblem& p, const Result& res) {
  validate(p);
  Built B;
  build(p, B);
  if (res.x.size() != B.map->num_shared())
    throw_invalid("result.x", "has " + std::to_string(res.x.size()) + " entries, expected " +
                                  std::to_string(B.map->num_shared()));
  std::vector<Eigen::VectorXd> u;
  B.map->forward(res.x, true, u, 1);
  std::vector<double> out;
  for (size_t g = 0; g < B.core.group_blocks.size(); ++g)
    for (int j : B.core.group_blocks[g]) {
      Eigen::VectorXd l = Eigen::VectorXd::Zero(B.blocks[j]->num_local());
      if (j < static_cast<int>(res.local.size()) && res.local[j].size() == l.size()) l = res.local[j];
      Eigen::MatrixXcd F;
      B.blocks[j]->value(u[g], l, F);
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXcd> eig(F, Eigen::EigenvaluesOnly);
      const double scale = std::max(1.0, eig.eigenvalues().cwiseAbs().maxCoeff());
      out.push_back(eig.eigenvalues().minCoeff() / scale);
    }
  return out;
}

Eigen::VectorXd SdpaExport::params_from_sdpa(const Eigen::VectorXd& sdpa_x) const {
  return x_p + N * sdpa_x.head(N.cols());
}

namespace {
void add_embedded(SdpaProblem& sp, int matrix, int block, const Eigen::MatrixXcd& H, double sign) {
  const int n = static_cast<int>(H.rows());
  // [Re, -Im; Im, Re], upper triangle.
  for (int c = 0; c < 2 * n; ++c)
    for (int rr = 0; rr <= c; ++rr) {
      const int i = rr % n, j = c % n;
      const bool top = rr < n, left = c < n;
      double v;
      if (top == left) {
        v = H(i, j).real();
      } else if (top) {  // top-right: -Im
        v = -H(i, j).imag();
      } else {
        v = H(i, j).imag();
      }
      v *= sign;
      if (v != 0.0) sp.entries.push_back({matrix, block, rr, c, v});
    }
}
}  // namespace

SdpaExport to_sdpa(const FrequencyLmiProblem& p) {
  validate(p);
  Built B;
  build(p, B);
  SdpaExport ex;
  ex.N = B.N;
  ex.x_p = B.xp;
  SdpaProblem& sp = ex.sdpa;
  const int mz = static_cast<int>(B.N.cols());
  const int nb = static_cast<int>(B.core.blocks.size());
  std::vector<int> local_first(nb);
  int m = mz;
  for (int j = 0; j < nb; ++j) {
    local_first[j] = m;
    m += B.blocks[j]->num_local();
  }
  sp.num_variables = m;
  sp.c = Eigen::VectorXd::Zero(m);
  sp.c.head(mz) = B.core.c;
  for (int j = 0; j < nb; ++j) sp.c.segment(local_first[j], B.blocks[j]->num_local()) = B.blocks[j]->local_cost();
  sp.objective_offset = B.core.offset;
  std::vector<int> group_of(nb);
  for (size_t g = 0; g < B.core.group_blocks.size(); ++g)
    for (int j : B.core.group_blocks[g]) group_of[j] = static_cast<int>(g);
  for (int j = 0; j < nb; ++j) sp.block_sizes.push_back(2 * B.blocks[j]->size());
  // F_0 (SDPA: Σ x_i F_i − F_0), so F_0 = −(constant part).
  std::vector<Eigen::VectorXd> u;
  B.reduced->forward(Eigen::VectorXd::Zero(mz), true, u, 1);
  for (int j = 0; j < nb; ++j) {
    Eigen::MatrixXcd F;
    B.blocks[j]->value(u[group_of[j]], Eigen::VectorXd::Zero(B.blocks[j]->num_local()), F);
    add_embedded(sp, 0, j, F, -1.0);
  }
  for (int i = 0; i < mz; ++i) {
    B.reduced->forward(Eigen::VectorXd::Unit(mz, i), false, u, 1);
    for (int j = 0; j < nb; ++j) {
      Eigen::MatrixXcd F;
      B.blocks[j]->apply(u[group_of[j]], Eigen::VectorXd::Zero(B.blocks[j]->num_local()), F);
      add_embedded(sp, i + 1, j, F, 1.0);
    }
  }
  for (int j = 0; j < nb; ++j) {
    const int nl = B.blocks[j]->num_local();
    const Eigen::VectorXd zero = Eigen::VectorXd::Zero(B.map->group_dim(group_of[j]));
    for (int s = 0; s < nl; ++s) {
      Eigen::MatrixXcd F;
      B.blocks[j]->apply(zero, Eigen::VectorXd::Unit(nl, s), F);
      add_embedded(sp, local_first[j] + s + 1, j, F, 1.0);
    }
  }
  return ex;
}

SdpaProblem to_sdpa_lifted(const FrequencyLmiProblem& p) {
  validate(p);
  Built B;
  build(p, B);
  const int ntheta = B.map->num_shared();
  const int r = p.nu + p.ny, q = p.ny, rq = r * q;
  const int ng = static_cast<int>(B.core.group_blocks.size());
  const int nb = static_cast<int>(B.core.blocks.size());
  const int neq = static_cast<int>(p.A_eq.rows());
  // Variables: θ (1..ntheta), then 2rq lifted coordinates per sample, then the Γ parameters.
  auto uvar = [&](int g, int t) { return ntheta + g * 2 * rq + t + 1; };
  std::vector<int> local_first(nb);
  int m = ntheta + ng * 2 * rq;
  for (int j = 0; j < nb; ++j) {
    local_first[j] = m;
    m += B.blocks[j]->num_local();
  }
  SdpaProblem sp;
  sp.num_variables = m;
  sp.c = Eigen::VectorXd::Zero(m);
  sp.c.head(ntheta) = B.c_theta;
  for (int j = 0; j < nb; ++j) sp.c.segment(local_first[j], B.blocks[j]->num_local()) = B.blocks[j]->local_cost();
  for (int j = 0; j < nb; ++j) sp.block_sizes.push_back(2 * B.blocks[j]->size());
  const int lp = nb;
  const int lp_rows = 2 * (ng * 2 * rq + neq);
  sp.block_sizes.push_back(-lp_rows);
  std::vector<int> group_of(nb);
  for (int g = 0; g < ng; ++g)
    for (int j : B.core.group_blocks[g]) group_of[j] = g;
  const int gdim = B.map->group_dim(0);
  for (int j = 0; j < nb; ++j) {
    const int nl = B.blocks[j]->num_local();
    const Eigen::VectorXd zl = Eigen::VectorXd::Zero(nl);
    Eigen::MatrixXcd F;
    B.blocks[j]->value(Eigen::VectorXd::Zero(gdim), zl, F);
    add_embedded(sp, 0, j, F, -1.0);
    for (int t = 0; t < gdim; ++t) {
      B.blocks[j]->apply(Eigen::VectorXd::Unit(gdim, t), zl, F);
      const int var = t < 2 * rq ? uvar(group_of[j], t) : ntheta;  // γ is the last θ entry
      add_embedded(sp, var, j, F, 1.0);
    }
    for (int s = 0; s < nl; ++s) {
      B.blocks[j]->apply(Eigen::VectorXd::Zero(gdim), Eigen::VectorXd::Unit(nl, s), F);
      add_embedded(sp, local_first[j] + s + 1, j, F, 1.0);
    }
  }
  // Ties u_kt = (P_k θ)_t and the equalities, each as a pair of opposite inequalities.
  int row = 0;
  auto pair = [&](const std::vector<std::pair<int, double>>& terms, double rhs) {
    for (double sign : {1.0, -1.0}) {
      for (const auto& [var, coef] : terms)
        if (coef != 0.0) sp.entries.push_back({var, lp, row, row, sign * coef});
      if (rhs != 0.0) sp.entries.push_back({0, lp, row, row, sign * rhs});
      ++row;
    }
  };
  int g = 0;
  int off = 0;
  std::vector<int> offs;
  for (int b = 0; b < q; ++b) {
    offs.push_back(off);
    off += r * p.column_params[b];
  }
  for (const auto& pt : p.points) {
    std::vector<Eigen::MatrixXcd> a;
    for (int b = 0; b < q; ++b) a.push_back(pt.basis[b] * pt.lift[b].transpose());
    for (size_t k = 0; k < pt.samples.size(); ++k, ++g)
      for (int part = 0; part < 2; ++part)
        for (int b = 0; b < q; ++b)
          for (int i = 0; i < r; ++i) {
            std::vector<std::pair<int, double>> terms{{uvar(g, part * rq + i + r * b), 1.0}};
            for (int c = 0; c < p.column_params[b]; ++c) {
              const cd v = a[b](static_cast<Eigen::Index>(k), c);
              terms.push_back({offs[b] + i + r * c + 1, -(part == 0 ? v.real() : v.imag())});
            }
            pair(terms, 0.0);
          }
  }
  for (int e = 0; e < neq; ++e) {
    std::vector<std::pair<int, double>> terms;
    for (int i = 0; i < p.A_eq.cols(); ++i) terms.push_back({i + 1, p.A_eq(e, i)});
    pair(terms, p.b_eq(e));
  }
  return sp;
}

}  // namespace fdtune::sdp
