// Interior-point core: infeasible primal-dual path following, HKM direction, Mehrotra
// predictor-corrector, local variables eliminated per block. See docs/SOLVER.md.
#include "ipm_core.h"

#include <Eigen/Eigenvalues>

#if defined(__linux__)
#include <sys/mman.h>
#endif

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <complex>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <mutex>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace fdtune::sdp {

std::string to_string(Status status) {
  switch (status) {
    case Status::Optimal: return "optimal";
    case Status::Infeasible: return "infeasible";
    case Status::Unbounded: return "unbounded";
    case Status::IterationLimit: return "iteration_limit";
    case Status::TimeLimit: return "time_limit";
    case Status::Cancelled: return "cancelled";
    case Status::NumericalTrouble: return "numerical_trouble";
  }
  return "unknown";
}

struct Workspace::Impl {
  detail::Workspace<std::complex<double>> structured;
  detail::Workspace<double> generic;
};
Workspace::Workspace() : impl_(std::make_unique<Impl>()) {}
Workspace::~Workspace() = default;
detail::Workspace<std::complex<double>>& Workspace::structured() { return impl_->structured; }
detail::Workspace<double>& Workspace::generic() { return impl_->generic; }

namespace detail {

namespace {
// The recycled large buffer (LaneBuffer::reserve): a fresh mapping of the paper step's ~50 MB
// store costs a page fault per 2 MB page, 5 ms in a good moment and 50 ms in a bad one in the VMs
// fdtune runs on (a fresh workspace's step: 0.569 s against 0.515 s reused, session 19).
constexpr std::size_t kRecycleBytes = std::size_t(32) << 20;
std::mutex recycle_mutex;
void* recycled = nullptr;
std::size_t recycled_bytes = 0;

void release_buffer(void* raw, std::size_t bytes) {
  if (!raw) return;
  if (bytes >= kRecycleBytes) {
    std::lock_guard<std::mutex> lk(recycle_mutex);
    if (bytes > recycled_bytes) {  // (keep the larger one)
      std::swap(raw, recycled);
      recycled_bytes = bytes;
    }
  }
  std::free(raw);
}
}  // namespace

LaneBuffer::~LaneBuffer() { release_buffer(raw_, bytes_); }

void LaneBuffer::reserve(std::size_t n, int threads) {
  if (n <= capacity_) return;
  release_buffer(raw_, bytes_);
  raw_ = nullptr;
  data_ = nullptr;
  capacity_ = 0;
  bytes_ = 0;
  std::size_t bytes = n * sizeof(double) + 64;
  if (bytes >= kRecycleBytes) {
    std::lock_guard<std::mutex> lk(recycle_mutex);
    if (recycled && recycled_bytes >= bytes && recycled_bytes <= 2 * bytes) {
      raw_ = recycled;
      bytes = recycled_bytes;
      recycled = nullptr;
      recycled_bytes = 0;
    }
  }
  if (raw_) {  // recycled: zeroed here, in parallel (its pages are mapped already)
    const auto addr = reinterpret_cast<std::uintptr_t>(raw_);
    data_ = reinterpret_cast<double*>((addr + 63) & ~std::uintptr_t(63));
    capacity_ = (bytes - 64) / sizeof(double);
    bytes_ = bytes;
    constexpr int kParts = 16;
    const std::size_t part = (capacity_ + kParts - 1) / kParts;
    fdtune::detail::parallel_for(kParts, threads, [&](int i, int) {
      const std::size_t b = std::min(capacity_, i * part), e = std::min(capacity_, b + part);
      if (e > b) std::memset(static_cast<void*>(data_ + b), 0, (e - b) * sizeof(double));
    });
    return;
  }
  // calloc: zeroed (the kernels' unused lanes then hold finite values) without a pass over the
  // memory when it comes fresh from the system, as a large block does.
  raw_ = std::calloc(bytes, 1);
  if (!raw_) throw std::bad_alloc();
  bytes_ = bytes;
  const auto addr = reinterpret_cast<std::uintptr_t>(raw_);
  data_ = reinterpret_cast<double*>((addr + 63) & ~std::uintptr_t(63));
  capacity_ = n;
#ifdef MADV_HUGEPAGE
  // Transparent huge pages where the system offers them on request: at the paper's size the
  // store is ~95 MB, ~23 000 page faults of 4 KB (each ~10 µs in a VM) against ~50 of 2 MB.
  const std::uintptr_t page = std::uintptr_t(2) << 20;
  const std::uintptr_t lo = (addr + page - 1) & ~(page - 1), hi = (addr + bytes) & ~(page - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);
#endif
}

namespace {

using Clock = std::chrono::steady_clock;

double real_trace_product(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a.array() * b.transpose().array()).sum();
}
double real_trace_product(const Eigen::MatrixXcd& a, const Eigen::MatrixXcd& b) {
  return (a.array() * b.transpose().array()).sum().real();
}

/// a ← (a + a^H) / 2 in place (square a).
template <typename Scalar>
void hermitian_part(Mat<Scalar>& a) {
  const Eigen::Index n = a.rows();
  for (Eigen::Index c = 0; c < n; ++c) {
    a(c, c) = Eigen::numext::real(a(c, c));
    for (Eigen::Index r = c + 1; r < n; ++r) {
      const Scalar v = (a(r, c) + Eigen::numext::conj(a(c, r))) * 0.5;
      a(r, c) = v;
      a(c, r) = Eigen::numext::conj(v);
    }
  }
}

/// The per-block matrix work of an iteration with the block size N known at compile time
/// (N = Eigen::Dynamic for other sizes): fixed-size products and factorisations on the stack,
/// several times faster than dynamic-size Eigen at 2×2 … 6×6. Inputs are copied out of the
/// workspace matrices and results written back through Maps (they are sized once, before the
/// iterations).
template <typename Scalar, int N>
struct BlockOps {
  using F = Eigen::Matrix<Scalar, N, N>;
  using CMap = Eigen::Map<const F>;
  using MMap = Eigen::Map<F>;
  /// A fixed-size copy (Eigen's products of fixed-size Maps run ~8x slower than of owned
  /// fixed-size matrices); a Map for Dynamic.
  static auto in(const Mat<Scalar>& a) {
    if constexpr (N == Eigen::Dynamic) {
      return CMap(a.data(), a.rows(), a.cols());
    } else {
      return F(CMap(a.data(), a.rows(), a.cols()));
    }
  }
  static MMap out(Mat<Scalar>& a) { return MMap(a.data(), a.rows(), a.cols()); }

  /// A = L L^H from A's lower triangle (A Hermitian); false unless positive definite (or if
  /// A holds NaN). Real diagonal, so no complex division and no norms (Eigen's LLT spends
  /// most of a 6×6 factorisation in hypot for its l1-norm).
  template <typename AT>
  static bool cholesky(const AT& A, F& L) {
    const Eigen::Index n = A.rows();
    L.setZero(n, n);
    for (Eigen::Index j = 0; j < n; ++j) {
      double d = Eigen::numext::real(A(j, j));
      for (Eigen::Index k = 0; k < j; ++k) d -= Eigen::numext::abs2(L(j, k));
      if (!(d > 0)) return false;
      const double ljj = std::sqrt(d), inv = 1.0 / ljj;
      L(j, j) = ljj;
      for (Eigen::Index i = j + 1; i < n; ++i) {
        Scalar v = A(i, j);
        for (Eigen::Index k = 0; k < j; ++k) v -= L(i, k) * Eigen::numext::conj(L(j, k));
        L(i, j) = v * inv;
      }
    }
    return true;
  }
  /// L^-1 of a lower-triangular L with a real positive diagonal.
  static F lower_inverse(const F& L) {
    const Eigen::Index n = L.rows();
    F X = F::Zero(n, n);
    for (Eigen::Index j = 0; j < n; ++j) {
      X(j, j) = 1.0 / Eigen::numext::real(L(j, j));
      for (Eigen::Index i = j + 1; i < n; ++i) {
        Scalar v(0);
        for (Eigen::Index k = j; k < i; ++k) v += L(i, k) * X(k, j);
        X(i, j) = -v / Eigen::numext::real(L(i, i));
      }
    }
    return X;
  }
  /// S^-1 = X^H X with X = chol(S)^-1; false if S or Z is not positive definite.
  template <typename PB>
  static bool factor(PB& b) {
    F Ls, Lz;
    if (!cholesky(in(b.S), Ls) || !cholesky(in(b.Z), Lz)) return false;
    const F Xs = lower_inverse(Ls);
    out(b.Sinv).noalias() = Xs.adjoint() * Xs;
    hermitian_part(b.Sinv);
    return true;
  }
  /// dst = target S^-1 - Z - S^-1 A Z [- S^-1 dSa dZa] (W, with A = Rp).
  template <typename PB>
  static void target_minus(PB& b, const Mat<Scalar>& A, double target, bool predictor, Mat<Scalar>& dst) {
    const auto Sinv = in(b.Sinv);
    const auto Z = in(b.Z);
    F d = Sinv * target - Z;
    F t = Sinv * in(A);
    d.noalias() -= t * Z;
    if (!predictor) {
      t.noalias() = Sinv * in(b.dSa);
      d.noalias() -= t * in(b.dZa);
    }
    out(dst) = d;
  }
  /// dst = W - S^-1 A Z (the dual direction from W = T - S^-1 Rp Z and A = dS - Rp).
  template <typename PB>
  static void w_minus(PB& b, const Mat<Scalar>& A, Mat<Scalar>& dst) {
    const F t = in(b.Sinv) * in(A);
    F d = in(b.W);
    d.noalias() -= t * in(b.Z);
    out(dst) = d;
  }
  /// Whether A + alpha D is positive definite (Cholesky test).
  static bool definite_at(const Mat<Scalar>& A, const Mat<Scalar>& D, double alpha) {
    const F t = in(A) + alpha * in(D);
    F L;
    return cholesky(t, L);
  }
  /// Largest α ≤ ∞ with A + α D ⪰ 0 (A ≻ 0) from the smallest eigenvalue of X D X^H, X = chol(A)^-1
  /// (recomputed here: only the few blocks that fail the Cholesky test need it).
  static double max_step(const Mat<Scalar>& A, const Mat<Scalar>& D) {
    F L;
    if (!cholesky(in(A), L)) return 0.0;
    const F X = lower_inverse(L);
    const F t = X * in(D);
    F h;
    h.noalias() = t * X.adjoint();
    const F hh = (h + h.adjoint()) * 0.5;
    const Eigen::SelfAdjointEigenSolver<F> eig(hh, Eigen::EigenvaluesOnly);
    const double lmin = eig.eigenvalues().minCoeff();
    if (!std::isfinite(lmin)) return 0.0;
    return lmin < 0 ? -1.0 / lmin : std::numeric_limits<double>::infinity();
  }
};

/// Calls fn(BlockOps<Scalar, N>{}) with N = n for the common small sizes, else Dynamic.
template <typename Scalar, typename Fn>
void with_block_ops(Eigen::Index n, Fn&& fn) {
  switch (n) {
    case 2: fn(BlockOps<Scalar, 2>{}); return;
    case 3: fn(BlockOps<Scalar, 3>{}); return;
    case 4: fn(BlockOps<Scalar, 4>{}); return;
    case 6: fn(BlockOps<Scalar, 6>{}); return;
    default: fn(BlockOps<Scalar, Eigen::Dynamic>{}); return;
  }
}

/// y ← H_ll^-1 y from the block's Cholesky factor.
template <typename PB, typename M>
void solve_hll(const PB& b, M& y) {
  b.HllL.template triangularView<Eigen::Lower>().solveInPlace(y);
  b.HllL.transpose().template triangularView<Eigen::Upper>().solveInPlace(y);
}

// Centrality correction: when the shorter step is below kCorrectBelow, aspire to kCorrectBy
// more and move the trial point's complementarity eigenvalues into [kCorrectMin, kCorrectMax]
// times the target.
// Not when more than max(kCorrectFew, blocks / kCorrectShare) blocks fall short: the step is then
// short everywhere, not held back by a few blocks.
// (kCorrectBelow 0.6, 0.7, 0.8: 23, 24, 23 iterations for the paper-size step and 129, -, 125 for
// the paper-size design; 0.6 runs the fewest extra passes.)
constexpr double kCorrectBelow = 0.6, kCorrectBy = 0.2, kCorrectMin = 0.1, kCorrectMax = 10.0;
constexpr int kCorrectFew = 64, kCorrectShare = 20;
constexpr int kStallWindow = 5;  // iterations without progress before a run counts as stalled
constexpr double kFuseNear = 30;  // residual pass alone within this factor of the tolerances (the gap falls ~10× per iteration near the end)
constexpr int kUnitBatches = 4;  // batches per work unit (fixed: determinism does not depend on threads)

}  // namespace

template <typename Scalar>
Result run_ipm(const CoreProblem<Scalar>& prob, const Options& opt, const WarmStart* warm, Workspace<Scalar>& ws) {
  using WS = Workspace<Scalar>;
  const auto t0 = Clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  const CoordinateMap& map = *prob.map;
  const int m = map.num_shared();
  const int nb = static_cast<int>(prob.blocks.size());
  const int ng = map.num_groups();
  constexpr int kBatchSize = BatchKernels<Scalar>::kBatch;
  // Batches [bstart[i], bstart[i + 1]) of at most kBatchSize groups (the kernels' plan, or every
  // kBatchSize groups) and work units of kUnitBatches batches.
  std::vector<int> bstart = prob.batch_starts;
  if (bstart.empty())
    for (int g = 0; g < ng; g += kBatchSize) bstart.push_back(g);
  bstart.push_back(ng);
  const int nbatches = static_cast<int>(bstart.size()) - 1;
  for (int i = 0; i < nbatches; ++i)
    if (bstart[i + 1] <= bstart[i] || bstart[i + 1] - bstart[i] > kBatchSize || (i == 0 && bstart[0] != 0))
      throw std::invalid_argument("run_ipm: batch_starts must rise from 0 in steps of 1.." + std::to_string(kBatchSize));
  std::vector<int> group_batch(static_cast<size_t>(ng), 0);
  for (int i = 0; i < nbatches; ++i)
    for (int g = bstart[i]; g < bstart[i + 1]; ++g) group_batch[g] = i;
  const int units = (nbatches + kUnitBatches - 1) / kUnitBatches;
  auto unit_batches = [&](int unit) {
    return std::make_pair(unit * kUnitBatches, std::min(nbatches, (unit + 1) * kUnitBatches));
  };
  auto unit_groups = [&](int unit) {
    const auto [b0, b1] = unit_batches(unit);
    return std::make_pair(bstart[b0], bstart[b1]);
  };
  if (!(opt.dual_feasibility_tolerance >= 0) || !std::isfinite(opt.dual_feasibility_tolerance))
    throw std::invalid_argument("sdp::Options::dual_feasibility_tolerance = " + std::to_string(opt.dual_feasibility_tolerance) +
                                " (must be finite and >= 0; 0: feasibility_tolerance)");
  const double dres_tolerance = opt.dual_feasibility_tolerance > 0 ? opt.dual_feasibility_tolerance : opt.feasibility_tolerance;
  const int threads = std::max(1, opt.threads);
  double newton_time = 0;
  std::atomic<bool> cancelled{false};
  auto poll = [&] {
    if (opt.cancel && opt.cancel->load(std::memory_order_relaxed)) cancelled.store(true);
    return !cancelled.load(std::memory_order_relaxed);
  };
  // Work units: fixed runs of batches (the decomposition does not depend on threads); per_unit
  // gets the unit's groups [begin, end).
  auto for_units = [&](const std::function<void(int unit, int begin, int end)>& per_unit) {
    parallel_for(units, threads, [&](int unit, int) {
      if (!poll()) return;
      const auto [begin, end] = unit_groups(unit);
      per_unit(unit, begin, end);
    });
  };
  // fn(g0, count) for each batch of a unit.
  auto each_batch = [&](int unit, const std::function<void(int, int)>& fn) {
    const auto [b0, b1] = unit_batches(unit);
    for (int i = b0; i < b1; ++i) fn(bstart[i], bstart[i + 1] - bstart[i]);
  };
  // The batches of the units: `batched(g0, count)` does them, or returns false and `per_group`
  // runs for each of them.
  auto for_batches = [&](const std::function<bool(int, int)>& batched, const std::function<void(int)>& per_group) {
    for_units([&](int unit, int, int) {
      each_batch(unit, [&](int g0, int count) {
        if (batched(g0, count)) return;
        for (int g = g0; g < g0 + count; ++g) per_group(g);
      });
    });
  };
  auto for_groups = [&](const std::function<void(int)>& per_group) {
    for_units([&](int, int begin, int end) {
      for (int g = begin; g < end; ++g) per_group(g);
    });
  };

  std::vector<int> block_group(static_cast<size_t>(nb), 0);
  for (int g = 0; g < ng; ++g)
    for (int j : prob.group_blocks[g]) block_group[j] = g;
  // Blocks whose state the batched kernels keep in ws.lanes (reached through read/write).
  const BatchKernels<Scalar>* kern = prob.batch;
  std::vector<char> in_lanes(static_cast<size_t>(nb), 0);
  if (kern) {
    for (int j = 0; j < nb; ++j) in_lanes[j] = kern->stored(j) ? 1 : 0;
    kern->prepare(ws);
  }
  using BlockField = typename BatchKernels<Scalar>::Field;

  // ---- allocate -------------------------------------------------------------------------
  ws.blocks.resize(nb);
  ws.sums.assign(nb, {});
  ws.aff.assign(nb, {});
  ws.u.resize(ng);
  ws.du.resize(ng);
  ws.gu.resize(ng);
  ws.rg.resize(ng);
  ws.rs.resize(ng);
  ws.Hg.resize(ng);
  double total_n = 0, max_n = 0;
  for (int j = 0; j < nb; ++j) {
    total_n += prob.blocks[j]->size();
    max_n = std::max<double>(max_n, prob.blocks[j]->size());
  }
  // In parallel, without the cancellation poll (every block must be sized): the per-block
  // matrices of blocks outside the lane store, and the store's first touch (page faults cost
  // ~10 µs each in a VM).
  parallel_for(units, threads, [&](int unit, int) {
    const auto [begin, end] = unit_groups(unit);
    for (int g = begin; g < end; ++g) {
      const int p = map.group_dim(g);
      ws.gu[g].resize(p);
      ws.rg[g].resize(p);
      if (!prob.assemble) ws.Hg[g].resize(p, p);  // (the fused assembly has no group matrices)
      for (int j : prob.group_blocks[g]) {
        const Block<Scalar>& blk = *prob.blocks[j];
        auto& b = ws.blocks[j];
        const int n = blk.size();
        if (in_lanes[j]) {
          b = typename Workspace<Scalar>::PerBlock{};  // (a reused workspace may hold another problem's)
          Eigen::VectorXd l0 = Eigen::VectorXd::Zero(blk.num_local());
          if (warm && j < static_cast<int>(warm->local.size()) && warm->local[j].size() == blk.num_local())
            l0 = warm->local[j];
          kern->write_local(ws, j, l0);
          continue;
        }
        for (Mat<Scalar>* a : {&b.S, &b.Z, &b.Sinv, &b.F0, &b.Rp, &b.dS, &b.dZ, &b.dSa, &b.dZa, &b.W})
          a->setZero(n, n);  // sized once: the iterations map them as fixed-size blocks
        b.l = Eigen::VectorXd::Zero(blk.num_local());
        if (warm && j < static_cast<int>(warm->local.size()) && warm->local[j].size() == blk.num_local())
          b.l = warm->local[j];
        b.gl.resize(blk.num_local());
      }
    }
  });
  ws.x = Eigen::VectorXd::Zero(m);
  if (warm && warm->x.size() == m) ws.x = warm->x;

  // ---- constant terms and data norms ------------------------------------------------------
  map.forward(Eigen::VectorXd::Zero(m), true, ws.u, threads);
  double norm_f0_sq = 0, norm_c_sq = prob.c.squaredNorm();
  std::vector<double> f0_sq(static_cast<size_t>(nb), 0.0);
  for_batches([&](int g0, int count) { return kern && kern->constant_terms(ws, g0, count, f0_sq.data()); },
              [&](int g) {
    for (int j : prob.group_blocks[g]) {
      thread_local Mat<Scalar> F;
      Mat<Scalar>& F0 = in_lanes[j] ? F : ws.blocks[j].F0;
      prob.blocks[j]->value(ws.u[g], Eigen::VectorXd::Zero(prob.blocks[j]->num_local()), F0);
      f0_sq[j] = F0.squaredNorm();
      if (in_lanes[j]) kern->write(ws, j, BlockField::F0, F0);
    }
  });
  for (int j = 0; j < nb; ++j) {
    norm_f0_sq += f0_sq[j];
    norm_c_sq += prob.blocks[j]->local_cost().squaredNorm();
  }
  const double norm_f0 = std::sqrt(norm_f0_sq), norm_c = std::sqrt(norm_c_sq);
  // ||F_i|| of every variable from the Schur form with S^-1 = Z = I (CSDP's starting rule).
  double max_ratio = 0, max_fi = 0;
  ws.local_norms.assign(static_cast<size_t>(nb), {-1.0, -1.0});
  if (prob.assemble) {
    std::vector<char> unused(nb, 1);
    prob.assemble(ws, unused, ws.M, threads, poll, true, nullptr);
  } else {
    for_batches([&](int g0, int count) { return prob.batch && prob.batch->norms(ws, ws.Hg, g0, count); },
                [&](int g) {
      ws.Hg[g].setZero();
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        const int n = prob.blocks[j]->size();
        thread_local Mat<Scalar> I;
        if (I.rows() != n) I = Mat<Scalar>::Identity(n, n);
        prob.blocks[j]->schur(I, I, ws.Hg[g], b.Hul, b.Hll);
      }
    });
    map.hessian(ws.Hg, ws.M, threads);
  }
  {
    for (int i = 0; i < m; ++i) {
      const double fi = std::sqrt(std::max(0.0, ws.M(i, i)));
      max_fi = std::max(max_fi, fi);
      max_ratio = std::max(max_ratio, (1 + std::abs(prob.c(i))) / (1 + fi));
    }
    for (int j = 0; j < nb; ++j) {
      if (const auto& ln = ws.local_norms[static_cast<size_t>(j)]; ln[0] >= 0) {
        max_fi = std::max(max_fi, ln[0]);
        max_ratio = std::max(max_ratio, ln[1]);
        continue;
      }
      const auto& b = ws.blocks[j];
      // (a cancelled pass leaves blocks unsized; the result is then discarded)
      const Eigen::Index nl = std::min<Eigen::Index>(b.Hll.rows(), prob.blocks[j]->num_local());
      for (Eigen::Index s = 0; s < nl; ++s) {
        const double fi = std::sqrt(std::max(0.0, b.Hll(s, s)));
        max_fi = std::max(max_fi, fi);
        max_ratio = std::max(max_ratio, (1 + std::abs(prob.blocks[j]->local_cost()(s))) / (1 + fi));
      }
    }
  }
  // CSDP's rule takes the total dimension; with thousands of blocks that puts Z so far out that
  // the first iterations only shrink it (paper-size step: 30 iterations against 26, and the design's
  // warm-x starts, Z = scale S^-1, stalled a few digits short). The largest block's size is the
  // same rule for one block.
  const double z_scale = 10.0 * std::max(1.0, max_n * max_ratio);
  const double s_scale = 10.0 * std::max(1.0, (1 + std::max(max_fi, norm_f0)) / std::sqrt(total_n));

  // ---- starting point ---------------------------------------------------------------------
  const bool warm_x = warm && warm->x.size() == m;
  map.forward(ws.x, true, ws.u, threads);
  // The batches the kernels start (cold, or warm x without warm Z: the rules in lanes), then the rest.
  std::vector<char> started(static_cast<size_t>(nbatches), 0);
  if (kern && (!warm_x || warm->Z.empty()))
    for_units([&](int unit, int, int) {
      const auto [b0, b1] = unit_batches(unit);
      for (int i = b0; i < b1; ++i) {
        const int g0 = bstart[i], count = bstart[i + 1] - bstart[i];
        started[static_cast<size_t>(i)] =
            (warm_x ? kern->warm_start(ws, g0, count, s_scale * z_scale * 1e-4) : kern->cold_start(ws, g0, count, s_scale, z_scale)) ? 1 : 0;
      }
    });
  for_groups([&](int g) {
    if (started[static_cast<size_t>(group_batch[g])]) return;
    for (int j : prob.group_blocks[g]) {
      auto& b = ws.blocks[j];
      const int n = prob.blocks[j]->size();
      thread_local Mat<Scalar> tS, tZ;
      thread_local Eigen::VectorXd tl;
      const bool lanes_j = in_lanes[j];
      Mat<Scalar>& S = lanes_j ? tS : b.S;
      Mat<Scalar>& Z = lanes_j ? tZ : b.Z;
      if (warm_x) {
        if (lanes_j) kern->read_local(ws, j, tl);
        prob.blocks[j]->value(ws.u[g], lanes_j ? tl : b.l, S);
        hermitian_part(S);
        Eigen::SelfAdjointEigenSolver<Mat<Scalar>> eig(S, Eigen::EigenvaluesOnly);
        const double lmin = eig.eigenvalues().minCoeff();
        const double floor = 1e-3 * (1 + eig.eigenvalues().cwiseAbs().maxCoeff());
        if (lmin < floor) S += Mat<Scalar>::Identity(n, n) * (floor - lmin);
        if (warm && j < static_cast<int>(warm->Z.size()) && warm->Z[j].rows() == n) {
          if constexpr (std::is_same_v<Scalar, double>) {
            Z = warm->Z[j].real();
          } else {
            Z = warm->Z[j];
          }
          Eigen::SelfAdjointEigenSolver<Mat<Scalar>> ez(Z, Eigen::EigenvaluesOnly);
          const double zmin = ez.eigenvalues().minCoeff();
          const double zfloor = 1e-3 * (1 + ez.eigenvalues().cwiseAbs().maxCoeff());
          if (zmin < zfloor) Z += Mat<Scalar>::Identity(n, n) * (zfloor - zmin);
        } else {
          Z = S.inverse() * (s_scale * z_scale * 1e-4);
        }
      } else {
        S = Mat<Scalar>::Identity(n, n) * s_scale;
        Z = Mat<Scalar>::Identity(n, n) * z_scale;
      }
      if (lanes_j) {
        kern->write(ws, j, BlockField::S, S);
        kern->write(ws, j, BlockField::Z, Z);
      }
    }
  });

  Result res;
  res.status = Status::IterationLimit;
  ws.rd.resize(m);
  int it = 0;
  int bad_steps = 0;
  double best_vals[5];
  std::fill(std::begin(best_vals), std::end(best_vals), std::numeric_limits<double>::infinity());
  int last_progress = 0;
  double ap = 0, ad = 0;
  int limiting_p = -1, limiting_d = -1;  // the blocks that limited the last primal and dual steps
  int exact_steps[2] = {-1, -1};           // exact steps the last predictor's / corrector's test computed (-1: none yet)
  int kind_limiting[2][2] = {{-1, -1}, {-1, -1}};  // the blocks that limited the last predictor's / corrector's steps (primal, dual)
  // The update S += α_p dS, Z += α_d dZ, l += α_p dl of an iteration is applied by the next
  // residual pass (one pass over the blocks fewer; with a fused assembly that pass is part of it);
  // `updated` marks the batches it has done.
  bool pending = false;
  double step[2] = {0, 0};
  std::vector<char> updated(static_cast<size_t>(nbatches), 0);
  auto update_group = [&](int g) {
    for (int j : prob.group_blocks[g]) {
      auto& b = ws.blocks[j];
      if (b.l.size() > 0) b.l += step[0] * b.dl;
      b.S += step[0] * b.dS;
      b.Z += step[1] * b.dZ;
    }
  };
  // The current iterate (x, l, Z) copied out of the workspace.
  auto capture = [&](Eigen::VectorXd& x, std::vector<Eigen::VectorXd>& local, std::vector<Eigen::MatrixXcd>& Zs) {
    x = ws.x;
    local.resize(nb);
    Zs.resize(nb);
    constexpr int kChunk = 256;
    parallel_for((nb + kChunk - 1) / kChunk, threads, [&](int chunk, int) {
      for (int j = chunk * kChunk; j < std::min(nb, (chunk + 1) * kChunk); ++j) {
        if (in_lanes[j]) {
          kern->read_local(ws, j, local[j]);
          if constexpr (std::is_same_v<Scalar, std::complex<double>>) {
            kern->read(ws, j, BlockField::Z, Zs[j]);  // (no temporary: 15 000 blocks at the paper's size)
          } else {
            Mat<Scalar> Z;
            kern->read(ws, j, BlockField::Z, Z);
            Zs[j] = Z.template cast<std::complex<double>>();
          }
          continue;
        }
        local[j] = ws.blocks[j].l;
        Zs[j] = ws.blocks[j].Z.template cast<std::complex<double>>();
      }
    });
  };
  // du from dx for the back substitutions (the kernels' own when the problem has them).
  auto forward_dx = [&] {
    if (prob.forward_direction) prob.forward_direction(ws.dx);
    else map.forward(ws.dx, false, ws.du, threads);
  };
  for (;; ++it) {
    if (!poll()) {
      res.status = Status::Cancelled;
      break;
    }
    if (elapsed() > opt.time_limit_s) {
      res.status = Status::TimeLimit;
      break;
    }
    // ---- residuals and objectives ---------------------------------------------------------
    std::vector<char> chol_ok(nb, 1);
    // (with the last iteration's update of S, Z and l, applied block by block in the same pass)
    auto residual_group = [&](int g) {
      if (pending) update_group(g);
      ws.gu[g].setZero();
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        const Block<Scalar>& blk = *prob.blocks[j];
        blk.value(ws.u[g], b.l, b.Rp);
        b.Rp -= b.S;
        hermitian_part(b.Rp);
        bool ok = false;
        with_block_ops<Scalar>(b.S.rows(), [&](auto ops) { ok = decltype(ops)::factor(b); });
        if (!ok) {
          chol_ok[j] = 0;
          continue;
        }
        blk.adjoint(b.Z, ws.gu[g], b.gl);
        b.rdl = blk.local_cost() - b.gl;
        auto& sums = ws.sums[j];
        sums[WS::kCost] = blk.local_cost().dot(b.l);
        sums[WS::kF0Z] = real_trace_product(b.F0, b.Z);
        sums[WS::kRp] = b.Rp.squaredNorm();
        sums[WS::kRdl] = b.rdl.squaredNorm();
        sums[WS::kGl] = b.gl.squaredNorm();
        sums[WS::kSZ] = real_trace_product(b.S, b.Z);
      }
    };
    // With a fused Newton assembly the residual pass runs inside it, batch by batch, right before
    // the batch's Schur pieces (which then find S^-1 and Z in cache). Not when the last iterate
    // was within kFuseNear of every tolerance: this one may stop, and its matrix would be wasted
    // (a pass like this one); the two ways give the same values.
    std::vector<char> hll_ok(nb, 1);
    const bool fused = static_cast<bool>(prob.assemble);
    const bool near = it > 0 && res.gap <= kFuseNear * opt.gap_tolerance &&
                      res.primal_residual <= kFuseNear * opt.feasibility_tolerance &&
                      res.dual_residual <= kFuseNear * dres_tolerance;
    const bool fuse_residual = fused && !near;
    double fused_time = 0;
    if (fuse_residual) {
      const auto tf = Clock::now();
      const FusedResidual fr{pending ? step : nullptr, &chol_ok, &updated, &ws.grad, &ws.rhs_fused, &ws.x};
      prob.assemble(ws, hll_ok, ws.M, threads, poll, false, &fr);
      fused_time = std::chrono::duration<double>(Clock::now() - tf).count();
    } else {
      map.forward(ws.x, true, ws.u, threads);
      for_units([&](int unit, int, int) {
        each_batch(unit, [&](int g0, int count) {
          if (prob.batch && prob.batch->residual(ws, g0, count, pending ? step : nullptr, chol_ok)) return;
          for (int g = g0; g < g0 + count; ++g) residual_group(g);
        });
        const auto [b0, b1] = unit_batches(unit);
        std::fill(updated.begin() + b0, updated.begin() + b1, 1);
      });
    }
    if (cancelled) {
      res.status = Status::Cancelled;
      break;
    }
    pending = false;
    if (std::find(chol_ok.begin(), chol_ok.end(), 0) != chol_ok.end()) {
      res.status = Status::NumericalTrouble;
      res.message = "iterate left the cone (Cholesky of S or Z failed)";
      break;
    }
    if (!fuse_residual) map.adjoint(ws.gu, ws.grad, threads);  // 𝒜*(Z), shared part (the fused pass forms it)
    ws.rd = prob.c - ws.grad;
    double pobj = prob.c.dot(ws.x) + prob.offset, dobj_raw = 0, rp_sq = 0, rd_sq = ws.rd.squaredNorm(), sz = 0;
    double az_sq = ws.grad.squaredNorm();
    {
      std::array<double, 6> q{};
      for (int j = 0; j < nb; ++j)
        for (int k = 0; k < 6; ++k) q[k] += ws.sums[j][k];
      pobj += q[WS::kCost];
      dobj_raw -= q[WS::kF0Z];
      rp_sq += q[WS::kRp];
      rd_sq += q[WS::kRdl];
      az_sq += q[WS::kGl];
      sz += q[WS::kSZ];
    }
    if (cancelled) {  // the sums above are partial
      res.status = Status::Cancelled;
      break;
    }
    const double dobj = dobj_raw + prob.offset;
    const double mu = sz / total_n;
    const double pres = std::sqrt(rp_sq) / (1 + norm_f0);
    const double dres = std::sqrt(rd_sq) / (1 + norm_c);
    const double gap = std::abs(pobj - dobj) / (1 + std::abs(pobj) + std::abs(dobj));
    res.objective = pobj;
    res.dual_objective = dobj;
    res.primal_residual = pres;
    res.dual_residual = dres;
    res.gap = gap;
    if (!std::isfinite(pobj) || !std::isfinite(dobj) || !std::isfinite(mu)) {
      res.status = Status::NumericalTrouble;
      res.message = "non-finite iterate";
      break;
    }
    if (it > 0 && opt.progress) {
      IterationInfo info{it, pobj, dobj, pres, dres, gap, mu, ap, ad, elapsed()};
      opt.progress(info);
    }
    if (gap <= opt.gap_tolerance && pres <= opt.feasibility_tolerance && dres <= dres_tolerance) {
      res.status = Status::Optimal;
      break;
    }
    if (dobj_raw > 0 && std::sqrt(az_sq) / dobj_raw <= opt.infeasibility_tolerance) {
      res.status = Status::Infeasible;
      res.message = "dual certificate: |A*(Z)| / -tr(F0 Z) = " + std::to_string(std::sqrt(az_sq) / dobj_raw);
      break;
    }
    {
      const double t = -(pobj - prob.offset);
      if (t > 0 && (std::sqrt(rp_sq) + norm_f0) / t <= opt.infeasibility_tolerance) {
        res.status = Status::Unbounded;
        res.message = "primal ray: objective decreases without bound";
        break;
      }
    }
    if (it >= opt.max_iterations) {
      res.status = Status::IterationLimit;
      break;
    }
    if (opt.snapshot_gap > 0 && res.snapshot.x.size() == 0 && std::max({gap, pres, dres}) <= opt.snapshot_gap)
      capture(res.snapshot.x, res.snapshot.local, res.snapshot.Z);
    // Stall: in kStallWindow iterations none of the gap, the residuals still above their
    // tolerance and μ improved by 10 % on its best value (e.g. a dual step collapsed to ~1e-16
    // while the primal takes full but empty steps). Stop instead of running to the limit.
    {
      // (and the infeasibility certificate ratio: an infeasible run converges in that alone)
      const double cert = dobj_raw > 0 ? std::sqrt(az_sq) / dobj_raw : std::numeric_limits<double>::infinity();
      const double vals[5] = {gap, pres, dres, mu, cert};
      const double tols[5] = {opt.gap_tolerance, opt.feasibility_tolerance, dres_tolerance, 0.0,
                              opt.infeasibility_tolerance};
      bool progress = it == 0;
      for (int q = 0; q < 5; ++q) {
        if (vals[q] > tols[q] && vals[q] < 0.9 * best_vals[q]) progress = true;
        best_vals[q] = std::min(best_vals[q], vals[q]);
      }
      if (progress) {
        last_progress = it;
      } else if (it - last_progress >= kStallWindow) {
        res.status = Status::NumericalTrouble;
        res.message = "no progress in " + std::to_string(kStallWindow) + " iterations (last steps " +
                      std::to_string(ap) + ", " + std::to_string(ad) + ")";
        break;
      }
    }

    // ---- Newton matrix ----------------------------------------------------------------------
    const auto tn = Clock::now();
    newton_time += fused_time;
    if (fused && !fuse_residual) prob.assemble(ws, hll_ok, ws.M, threads, poll, false, nullptr);
    if (!fused)
      for_batches([&](int g0, int count) { return prob.batch && prob.batch->schur(ws, ws.Hg, g0, count, hll_ok); },
                [&](int g) {
          ws.Hg[g].setZero();
          for (int j : prob.group_blocks[g]) {
            auto& b = ws.blocks[j];
            prob.blocks[j]->schur(b.Sinv, b.Z, ws.Hg[g], b.Hul, b.Hll);
            if (b.Hll.rows() > 0) {
              Eigen::LLT<Eigen::MatrixXd> llt(b.Hll);
              if (llt.info() != Eigen::Success) {
                hll_ok[j] = 0;
                continue;
              }
              b.HllL = llt.matrixL();
              b.HllInvHlu = b.Hul.transpose();
              solve_hll(b, b.HllInvHlu);
              mul_sub(ws.Hg[g], b.Hul, b.HllInvHlu);
            }
          }
        });
    if (cancelled) {
      res.status = Status::Cancelled;
      break;
    }
    if (std::find(hll_ok.begin(), hll_ok.end(), 0) != hll_ok.end()) {
      res.status = Status::NumericalTrouble;
      res.message = "local Schur block not positive definite";
      break;
    }
    if (!fused) map.hessian(ws.Hg, ws.M, threads);
    if (m > 0) {
      ws.M_llt.compute(ws.M);
      if (ws.M_llt.info() != Eigen::Success) {
        const double reg = 1e-13 * std::max(1.0, ws.M.diagonal().cwiseAbs().maxCoeff());
        ws.M.diagonal().array() += reg;
        ws.M_llt.compute(ws.M);
        if (ws.M_llt.info() != Eigen::Success) {
          res.status = Status::NumericalTrouble;
          res.message = "Newton matrix not positive definite";
          break;
        }
      }
    }
    newton_time += std::chrono::duration<double>(Clock::now() - tn).count();

    // ---- direction for a given T (dZ = herm(T - S^-1 dS Z)) -------------------------------
    auto direction = [&](bool predictor, double target) {
      if (!(predictor && fused))  // (the fused assembly formed the predictor's first half)
        for_batches([&](int g0, int count) {
        return prob.batch && prob.batch->direction_rhs(ws, ws.rg, g0, count, predictor, target);
      }, [&](int g) {
        ws.rg[g].setZero();
        for (int j : prob.group_blocks[g]) {
          auto& b = ws.blocks[j];
          const Block<Scalar>& blk = *prob.blocks[j];
          // W = T - S^-1 Rp Z with T = target S^-1 - Z [- S^-1 dSa dZa]
          with_block_ops<Scalar>(b.S.rows(), [&](auto ops) {
            decltype(ops)::target_minus(b, b.Rp, target, predictor, b.W);
          });
          blk.adjoint(b.W, ws.rg[g], b.gl);
          b.rl = b.gl - b.rdl;
          if (b.rl.size() > 0) {
            b.yl = b.rl;
            solve_hll(b, b.yl);
            mul_sub(ws.rg[g], b.Hul, b.yl);
          }
        }
      });
      if (predictor && fuse_residual) ws.rhs = ws.rhs_fused;  // (the fused pass formed it)
      else if (!predictor && prob.corrector_rhs) prob.corrector_rhs(target, ws.rhs, threads);
      else map.adjoint(ws.rg, ws.rhs, threads);
      ws.rhs -= ws.rd;
      ws.dx = m > 0 ? Eigen::VectorXd(ws.M_llt.solve(ws.rhs)) : Eigen::VectorXd();
      forward_dx();
    };
    // The second half of the direction for group g, block by block (dl, dS, dZ; aff).
    auto back_group = [&](int g, bool predictor) {
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        const Block<Scalar>& blk = *prob.blocks[j];
        if (b.rl.size() > 0) {
          b.dl = b.yl;
          mul_sub(b.dl, b.HllInvHlu, ws.du[g]);
        } else {
          b.dl.resize(0);
        }
        // dS = A + Rp, A = the linear part at (du, dl); dZ = herm(T - S^-1 dS Z) = herm(W - S^-1 A Z)
        blk.apply(ws.du[g], b.dl, b.dS);
        with_block_ops<Scalar>(b.S.rows(), [&](auto ops) { decltype(ops)::w_minus(b, b.dS, b.dZ); });
        b.dS += b.Rp;
        hermitian_part(b.dZ);
        if (predictor)
          ws.aff[j] = {real_trace_product(b.S, b.dZ), real_trace_product(b.dS, b.Z), real_trace_product(b.dS, b.dZ)};
      }
    };
    // The batch [g0, g0 + count) of a work unit: batched (with the step test if given) or block
    // by block; false if block by block (the test then is the caller's).
    using StepTest = typename BatchKernels<Scalar>::StepTest;
    auto back_batch = [&](int g0, int count, bool predictor, double target, const StepTest* test) {
      if (prob.batch && prob.batch->direction_back(ws, ws.du, g0, count, predictor, target, test)) return true;
      for (int g = g0; g < g0 + count; ++g) back_group(g, predictor);
      return false;
    };
    // The second half of the direction and the step lengths, in one pass over the blocks:
    // min(cap, largest step to the boundary) over the blocks. A block whose S + a dS passes a
    // Cholesky test cannot lower the minimum below a (S + α dS ≻ 0 on [0, a] by convexity), so
    // only blocks that fail it get the exact eigenvalue computation. Every work unit starts at
    // the smallest exact step of the blocks that limited the previous call and the previous call
    // of the same kind (they usually limit again; their batches' directions are formed first),
    // or of a pilot sample when that start did poorly last time, so few blocks fail; the minimum
    // is the exact value of the limiting block, and the units (fixed) and their start do not
    // depend on the thread count.
    auto back_steps = [&](bool predictor, double target, double cap, double& alpha_p, double& alpha_d,
                          std::vector<int>* below = nullptr) {
      std::atomic<int> n_exact{0};
      auto limit = [&](int j, bool dual, double& a) {  // the exact step of block j if it fails the test at a
        const auto& b = ws.blocks[j];
        thread_local Mat<Scalar> tA, tD;
        if (in_lanes[j]) {
          kern->read(ws, j, dual ? BlockField::Z : BlockField::S, tA);
          kern->read(ws, j, dual ? BlockField::dZ : BlockField::dS, tD);
        }
        const Mat<Scalar>& A = in_lanes[j] ? tA : dual ? b.Z : b.S;
        const Mat<Scalar>& D = in_lanes[j] ? tD : dual ? b.dZ : b.dS;
        bool lowered = false;
        with_block_ops<Scalar>(prob.blocks[j]->size(), [&](auto ops) {
          using Ops = decltype(ops);
          if (Ops::definite_at(A, D, a)) return;
          n_exact.fetch_add(1, std::memory_order_relaxed);
          const double e = Ops::max_step(A, D);
          if (e < a) {
            a = e;
            lowered = true;
          }
        });
        return lowered;
      };
      std::vector<int> formed;  // the batches whose direction is formed before the pass
      auto form = [&](int j) {
        const int i = group_batch[block_group[j]];
        if (std::find(formed.begin(), formed.end(), i) != formed.end()) return;
        formed.push_back(i);
        back_batch(bstart[i], bstart[i + 1] - bstart[i], predictor, target, nullptr);
      };
      if (limiting_p >= 0) form(limiting_p);
      if (limiting_d >= 0) form(limiting_d);
      double start_p = cap, start_d = cap;
      // The smallest of the steps ap[t], ad[t] below start_p, start_d, and their blocks jp[t], jd[t].
      auto take_min = [&](const std::vector<double>& ap_t, const std::vector<int>& jp_t, const std::vector<double>& ad_t,
                          const std::vector<int>& jd_t) {
        for (size_t t = 0; t < ap_t.size(); ++t) {
          if (ap_t[t] < start_p) {
            start_p = ap_t[t];
            limiting_p = jp_t[t];
          }
          if (ad_t[t] < start_d) {
            start_d = ad_t[t];
            limiting_d = jd_t[t];
          }
        }
      };
      if (limiting_p >= 0) limit(limiting_p, false, start_p);
      if (limiting_d >= 0) limit(limiting_d, true, start_d);
      // Correction candidates: the blocks that fail at the starting steps plus kCorrectBy /
      // step_fraction, which bound correct's aspired steps from above (the same levels for every
      // unit and either path, so the same candidates).
      const double aspire_p = std::min(cap, start_p + kCorrectBy / opt.step_fraction);
      const double aspire_d = std::min(cap, start_d + kCorrectBy / opt.step_fraction);
      const int kind = predictor ? 0 : 1;
      // The blocks that limited the last test of the same kind (the corrector's often differ from
      // the predictor's) lower the start when they are below it.
      for (const bool dual : {false, true}) {
        const int j = kind_limiting[kind][dual ? 1 : 0];
        if (j < 0 || j == (dual ? limiting_d : limiting_p)) continue;
        form(j);
        if (limit(j, dual, dual ? start_d : start_p)) (dual ? limiting_d : limiting_p) = j;
      }
      // A pilot when the previous limiting block is a poor start (none yet, or the last such test
      // computed more exact steps than there are units: each unit then finds its own minimum
      // first): the exact steps of kPilot batches spread over the problem, in parallel, their
      // minimum the units' start. The minimum over all blocks is the same, so are the iterates.
      constexpr int kPilot = 32;  // batches (at most a quarter of them)
      const int npilot = std::min(kPilot, nbatches / 4);
      if ((limiting_p < 0 || exact_steps[kind] < 0 || exact_steps[kind] > units) && npilot >= 2) {
        std::vector<double> pp(npilot, start_p), pd(npilot, start_d);
        std::vector<int> qp(npilot, limiting_p), qd(npilot, limiting_d);
        parallel_for(npilot, threads, [&](int s, int) {
          const int i = static_cast<int>((static_cast<long long>(2 * s + 1) * nbatches) / (2 * npilot));
          back_batch(bstart[i], bstart[i + 1] - bstart[i], predictor, target, nullptr);  // (no test: the pass redoes it)
          for (const bool dual : {false, true})
            for (int g = bstart[i]; g < bstart[i + 1]; ++g)
              for (int j : prob.group_blocks[g])
                if (limit(j, dual, dual ? pd[s] : pp[s])) (dual ? qd[s] : qp[s]) = j;
        });
        take_min(pp, qp, pd, qd);
      }
      std::vector<double> sp(units, start_p), sd(units, start_d);
      std::vector<int> jp(units, limiting_p), jd(units, limiting_d);
      std::vector<std::vector<int>> below_u(below ? units : 0);
      for_units([&](int unit, int, int) {
        double ap_u = start_p, ad_u = start_d;
        int jp_u = limiting_p, jd_u = limiting_d;
        std::vector<int> fail_p, fail_d, below_b;
        each_batch(unit, [&](int g0, int count) {
          // A batch tests its lanes at the batch's starting a; a lane that failed is tested again
          // at the (possibly lowered) current a before its exact step is computed.
          const StepTest test{ap_u, ad_u, &fail_p, &fail_d, aspire_p, aspire_d, below ? &below_b : nullptr};
          if (back_batch(g0, count, predictor, target, &test)) {
            for (int j : fail_p)
              if (limit(j, false, ap_u)) jp_u = j;
            for (int j : fail_d)
              if (limit(j, true, ad_u)) jd_u = j;
            if (below) below_u[unit].insert(below_u[unit].end(), below_b.begin(), below_b.end());
            return;
          }
          for (const bool dual : {false, true})
            for (int g = g0; g < g0 + count; ++g)
              for (int j : prob.group_blocks[g])
                if (limit(j, dual, dual ? ad_u : ap_u)) (dual ? jd_u : jp_u) = j;
          if (below)
            for (int g = g0; g < g0 + count; ++g)
              for (int j : prob.group_blocks[g]) {
                const auto& b = ws.blocks[j];
                with_block_ops<Scalar>(prob.blocks[j]->size(), [&](auto ops) {
                  using Ops = decltype(ops);
                  if (!Ops::definite_at(b.S, b.dS, aspire_p) || !Ops::definite_at(b.Z, b.dZ, aspire_d)) below_u[unit].push_back(j);
                });
              }
        });
        sp[unit] = ap_u;
        sd[unit] = ad_u;
        jp[unit] = jp_u;
        jd[unit] = jd_u;
      });
      exact_steps[kind] = n_exact.load();
      if (below) {
        below->clear();
        for (const std::vector<int>& v : below_u) below->insert(below->end(), v.begin(), v.end());
      }
      take_min(sp, jp, sd, jd);
      alpha_p = start_p;
      alpha_d = start_d;
      kind_limiting[kind][0] = limiting_p;
      kind_limiting[kind][1] = limiting_d;
    };

    // Centrality correction (Gondzio's, for HKM): when the corrector's step is short, the few
    // blocks that cannot take the aspired step α̃ = min(1, α + kCorrectBy) get a corrected target:
    // at the trial point (S̃, Z̃) = (S + α̃_p dS, Z + α̃_d dZ) the eigenvalues λ of S̃ Z̃ (of
    // L^H Z̃ L = Q Λ Q^H with S̃ = L L^H, or mirrored through Z̃'s factor when S̃ is not
    // definite) are moved into [β_min, β_max] μ_t (μ_t the corrector's target), the change
    // R = L Q (Λ_t − Λ) Q^H L^-1 enters as W += S^-1 R, and the direction is solved again
    // with the same Newton matrix (its right-hand side only from those blocks) and its
    // second half redone over all blocks. Kept if the steps' sum grows, else undone.
    std::vector<Eigen::VectorXd> rgc;  // the correction's group right-hand sides (zero but where used)
    // The direction (dS, dZ, dl) of every block saved (save) or put back: the lane store's by the
    // kernels, the other blocks' in their own kept_* copies.
    auto keep_direction = [&](bool save) {
      if (kern) kern->keep_direction(ws, ws.kept_direction, save, threads);
      for_groups([&](int g) {
        for (int j : prob.group_blocks[g]) {
          if (in_lanes[j]) continue;
          auto& b = ws.blocks[j];
          if (save) {
            b.kept_dS = b.dS;
            b.kept_dZ = b.dZ;
            b.kept_dl = b.dl;
          } else {
            b.dS.swap(b.kept_dS);
            b.dZ.swap(b.kept_dZ);
            b.dl.swap(b.kept_dl);
          }
        }
      });
    };
    auto correct = [&](double target, const std::vector<int>& cand, double& alpha_p, double& alpha_d) {
      const double at = std::min(1.0, opt.step_fraction * alpha_p + kCorrectBy);
      const double dt = std::min(1.0, opt.step_fraction * alpha_d + kCorrectBy);
      const double lo = kCorrectMin * target, hi = kCorrectMax * target;
      std::vector<Mat<Scalar>> Wc(cand.size());
      std::vector<char> use(cand.size(), 0);
      const int nc = static_cast<int>(cand.size());
      parallel_for((nc + 31) / 32, threads, [&](int chunk, int) {
        for (int c = chunk * 32; c < std::min(nc, chunk * 32 + 32); ++c) {
          const int j = cand[static_cast<size_t>(c)];
          Mat<Scalar> S, Z, dS, dZ;
          if (in_lanes[j]) {
            kern->read(ws, j, BlockField::S, S);
            kern->read(ws, j, BlockField::Z, Z);
            kern->read(ws, j, BlockField::dS, dS);
            kern->read(ws, j, BlockField::dZ, dZ);
          } else {
            const auto& b = ws.blocks[j];
            S = b.S, Z = b.Z, dS = b.dS, dZ = b.dZ;
          }
          const Mat<Scalar> St = S + at * dS, Zt = Z + dt * dZ;
          const Eigen::LLT<Mat<Scalar>> ls(St), lz(Zt);
          const bool sok = ls.info() == Eigen::Success, zok = lz.info() == Eigen::Success;
          if (sok == zok) continue;  // reaches α̃, or nothing to mirror through
          const Mat<Scalar> L = sok ? Mat<Scalar>(ls.matrixL()) : Mat<Scalar>(lz.matrixL());
          const Eigen::SelfAdjointEigenSolver<Mat<Scalar>> es(L.adjoint() * (sok ? Zt : St) * L);
          Eigen::VectorXd d = es.eigenvalues();
          for (Eigen::Index i = 0; i < d.size(); ++i) {
            const double l = d(i);
            d(i) = std::max(std::clamp(l, lo, hi) - l, -hi);
          }
          const Mat<Scalar> C = es.eigenvectors() * d.asDiagonal() * es.eigenvectors().adjoint();
          // S̃ Z̃ = L C L^-1 (L from S̃) or L^-H C L^H (L from Z̃)
          const Mat<Scalar> R = sok ? Mat<Scalar>(L * C * L.inverse()) : Mat<Scalar>(L.adjoint().inverse() * C * L.adjoint());
          Wc[static_cast<size_t>(c)] = S.llt().solve(R);
          use[static_cast<size_t>(c)] = Wc[static_cast<size_t>(c)].allFinite() ? 1 : 0;
        }
      });
      // (in block order, serially: blocks of one batch share its lanes)
      if (rgc.size() != ws.rg.size()) {
        rgc.resize(ws.rg.size());
        for (size_t g = 0; g < rgc.size(); ++g) rgc[g] = Eigen::VectorXd::Zero(ws.rg[g].size());
      }
      auto apply = [&](int j, const Mat<Scalar>& W, Eigen::VectorXd* r) {
        Eigen::VectorXd rj;
        if (in_lanes[j]) {
          kern->correct(ws, j, W, rj);
        } else {
          auto& b = ws.blocks[j];
          b.W += W;
          rj = Eigen::VectorXd::Zero(ws.rg[block_group[j]].size());
          Eigen::VectorXd gl;
          prob.blocks[j]->adjoint(W, rj, gl);
          if (gl.size() > 0) {
            b.rl += gl;
            solve_hll(b, gl);
            b.yl += gl;
            mul_sub(rj, b.Hul, gl);
          }
        }
        if (r) *r += rj;
      };
      int n_used = 0;
      for (int c = 0; c < nc; ++c)
        if (use[static_cast<size_t>(c)]) {
          const int j = cand[static_cast<size_t>(c)];
          apply(j, Wc[static_cast<size_t>(c)], &rgc[block_group[j]]);
          ++n_used;
        }
      if (n_used == 0) return;
      keep_direction(true);  // (copied back if the correction does not pay)
      const int limiting_p0 = limiting_p, limiting_d0 = limiting_d;
      Eigen::VectorXd rhs_c;
      map.adjoint(rgc, rhs_c, threads);
      for (int c = 0; c < nc; ++c) rgc[block_group[cand[static_cast<size_t>(c)]]].setZero();
      const Eigen::VectorXd dx0 = ws.dx;
      ws.dx += ws.M_llt.solve(rhs_c);
      forward_dx();
      double ap2 = 0, ad2 = 0;
      back_steps(false, target, 1.0 / opt.step_fraction, ap2, ad2);
      if (ap2 + ad2 > alpha_p + alpha_d) {
        alpha_p = ap2;
        alpha_d = ad2;
        ++res.corrections;
        return;
      }
      for (int c = 0; c < nc; ++c)
        if (use[static_cast<size_t>(c)]) apply(cand[static_cast<size_t>(c)], -Wc[static_cast<size_t>(c)], nullptr);
      ws.dx = dx0;
      forward_dx();
      keep_direction(false);
      limiting_p = limiting_p0;  // (alpha_p, alpha_d: unchanged)
      limiting_d = limiting_d0;
    };

    direction(true, 0.0);
    double app, adp;
    back_steps(true, 0.0, 1.0, app, adp);
    double sz_aff = 0;
    {
      for (int j = 0; j < nb; ++j) {
        if (!in_lanes[j]) {  // (the lane store keeps no predictor copy: its corrector runs on W')
          auto& b = ws.blocks[j];
          b.dSa.swap(b.dS);  // keep the predictor (no copy: the corrector overwrites dS, dZ)
          b.dZa.swap(b.dZ);
        }
        // tr((S + a dS)(Z + d dZ)) expanded
        const auto& sums = ws.sums[j];
        const auto& aff = ws.aff[j];
        sz_aff += sums[WS::kSZ] + adp * aff[0] + app * aff[1] + app * adp * aff[2];
      }
    }
    const double mu_aff = std::max(0.0, sz_aff / total_n);
    double sigma = std::pow(std::min(1.0, mu_aff / mu), 3);
    sigma = std::clamp(sigma, 0.0, 1.0);
    direction(false, sigma * mu);
    std::vector<int> candidates;
    back_steps(false, sigma * mu, 1.0 / opt.step_fraction, ap, ad, opt.centrality_correction ? &candidates : nullptr);
    if (opt.centrality_correction && !cancelled && std::min(ap, ad) * opt.step_fraction < kCorrectBelow &&
        static_cast<int>(candidates.size()) <= std::max(kCorrectFew, nb / kCorrectShare))
      correct(sigma * mu, candidates, ap, ad);
    if (cancelled) {
      res.status = Status::Cancelled;
      break;
    }
    ap = std::min(1.0, opt.step_fraction * ap);
    ad = std::min(1.0, opt.step_fraction * ad);
    if (!(ap > 1e-12) && !(ad > 1e-12)) {
      if (++bad_steps >= 3) {
        res.status = Status::NumericalTrouble;
        res.message = "steps collapsed";
        break;
      }
    } else {
      bad_steps = 0;
    }
    ws.x += ap * ws.dx;
    pending = true;
    step[0] = ap;
    step[1] = ad;
    std::fill(updated.begin(), updated.end(), 0);
  }
  if (pending) {  // the loop stopped before the residual pass had applied the last update
    std::vector<char> unused(static_cast<size_t>(nb), 1);
    map.forward(ws.x, true, ws.u, threads);  // (the fused pass forms u without writing ws.u)
    for (int i = 0; i < nbatches; ++i) {
      if (updated[static_cast<size_t>(i)]) continue;
      const int g0 = bstart[i], count = bstart[i + 1] - bstart[i];
      if (kern && kern->residual(ws, g0, count, step, unused)) continue;  // (its residuals unused)
      for (int g = g0; g < g0 + count; ++g) update_group(g);
    }
  }
  res.iterations = it;
  capture(res.x, res.local, res.Z);
  res.wall_time_s = elapsed();
  res.newton_time_s = newton_time;
  return res;
}

template Result run_ipm<double>(const CoreProblem<double>&, const Options&, const WarmStart*, Workspace<double>&);
template Result run_ipm<std::complex<double>>(const CoreProblem<std::complex<double>>&, const Options&,
                                               const WarmStart*, Workspace<std::complex<double>>&);

}  // namespace detail
}  // namespace fdtune::sdp
