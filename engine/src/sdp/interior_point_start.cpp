// The interior-point solve's set-up: work decomposition, storage, data norms, the starting
// point; and the copies of the iterate out of the workspace.
#include "block_ops.h"
#include "interior_point.h"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace fdtune::sdp::detail {

using namespace ipm_constants;

template <typename Scalar>
InteriorPoint<Scalar>::InteriorPoint(const CoreProblem<Scalar>& problem, const Options& options, const WarmStart* warm,
                                     Workspace<Scalar>& ws)
    : prob_(problem),
      opt_(options),
      warm_(warm),
      ws_(ws),
      map_(*problem.map),
      kern_(problem.batch),
      t0_(Clock::now()),
      m_(problem.map->num_shared()),
      nb_(static_cast<int>(problem.blocks.size())),
      ng_(problem.map->num_groups()) {
  plan_batches();
  dres_tolerance_ = opt_.dual_feasibility_tolerance > 0 ? opt_.dual_feasibility_tolerance : opt_.feasibility_tolerance;
  threads_ = std::max(1, opt_.threads);
  poll_fn_ = [this] { return poll(); };
  block_group_.assign(static_cast<size_t>(nb_), 0);
  for (int g = 0; g < ng_; ++g)
    for (int j : prob_.group_blocks[g]) block_group_[j] = g;
  in_lanes_.assign(static_cast<size_t>(nb_), 0);
  if (kern_) {
    for (int j = 0; j < nb_; ++j) in_lanes_[j] = kern_->stored(j) ? 1 : 0;
    kern_->prepare(ws_);
  }
  std::fill(std::begin(best_vals_), std::end(best_vals_), std::numeric_limits<double>::infinity());
}

template <typename Scalar>
void InteriorPoint<Scalar>::plan_batches() {
  // The kernels' plan, or every kBatchSize groups.
  bstart_ = prob_.batch_starts;
  if (bstart_.empty())
    for (int g = 0; g < ng_; g += kBatchSize) bstart_.push_back(g);
  bstart_.push_back(ng_);
  nbatches_ = static_cast<int>(bstart_.size()) - 1;
  for (int i = 0; i < nbatches_; ++i)
    if (bstart_[i + 1] <= bstart_[i] || bstart_[i + 1] - bstart_[i] > kBatchSize || (i == 0 && bstart_[0] != 0))
      throw std::invalid_argument("run_ipm: batch_starts must rise from 0 in steps of 1.." + std::to_string(kBatchSize));
  group_batch_.assign(static_cast<size_t>(ng_), 0);
  for (int i = 0; i < nbatches_; ++i)
    for (int g = bstart_[i]; g < bstart_[i + 1]; ++g) group_batch_[g] = i;
  units_ = (nbatches_ + kUnitBatches - 1) / kUnitBatches;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::poll() {
  if (opt_.cancel && opt_.cancel->load(std::memory_order_relaxed)) cancelled_.store(true);
  return !cancelled_.load(std::memory_order_relaxed);
}

template <typename Scalar>
void InteriorPoint<Scalar>::for_units(const std::function<void(int, int, int)>& per_unit) {
  parallel_for(units_, threads_, [&](int unit, int) {
    if (!poll()) return;
    const auto [begin, end] = unit_groups(unit);
    per_unit(unit, begin, end);
  });
}

template <typename Scalar>
void InteriorPoint<Scalar>::each_batch(int unit, const std::function<void(int, int)>& fn) const {
  const auto [b0, b1] = unit_batches(unit);
  for (int i = b0; i < b1; ++i) fn(bstart_[i], bstart_[i + 1] - bstart_[i]);
}

template <typename Scalar>
void InteriorPoint<Scalar>::for_batches(const std::function<bool(int, int)>& batched,
                                        const std::function<void(int)>& per_group) {
  for_units([&](int unit, int, int) {
    each_batch(unit, [&](int g0, int count) {
      if (batched(g0, count)) return;
      for (int g = g0; g < g0 + count; ++g) per_group(g);
    });
  });
}

template <typename Scalar>
void InteriorPoint<Scalar>::for_groups(const std::function<void(int)>& per_group) {
  for_units([&](int, int begin, int end) {
    for (int g = begin; g < end; ++g) per_group(g);
  });
}

template <typename Scalar>
void InteriorPoint<Scalar>::allocate() {
  ws_.blocks.resize(nb_);
  ws_.sums.assign(nb_, {});
  ws_.aff.assign(nb_, {});
  ws_.u.resize(ng_);
  ws_.du.resize(ng_);
  ws_.gu.resize(ng_);
  ws_.rg.resize(ng_);
  ws_.rs.resize(ng_);
  ws_.Hg.resize(ng_);
  for (int j = 0; j < nb_; ++j) {
    total_n_ += prob_.blocks[j]->size();
    max_n_ = std::max<double>(max_n_, prob_.blocks[j]->size());
  }
  // In parallel, without the cancellation poll (every block must be sized): the per-block
  // matrices of blocks outside the lane store, and the store's first touch.
  parallel_for(units_, threads_, [&](int unit, int) {
    const auto [begin, end] = unit_groups(unit);
    for (int g = begin; g < end; ++g) allocate_group(g);
  });
  ws_.x = Eigen::VectorXd::Zero(m_);
  if (warm_ && warm_->x.size() == m_) ws_.x = warm_->x;
}

template <typename Scalar>
void InteriorPoint<Scalar>::allocate_group(int g) {
  const int p = map_.group_dim(g);
  ws_.gu[g].resize(p);
  ws_.rg[g].resize(p);
  if (!prob_.assemble) ws_.Hg[g].resize(p, p);  // (the fused assembly has no group matrices)
  for (int j : prob_.group_blocks[g]) {
    const Block<Scalar>& blk = *prob_.blocks[j];
    auto& b = ws_.blocks[j];
    const int n = blk.size();
    const bool warm_l = warm_ && j < static_cast<int>(warm_->local.size()) && warm_->local[j].size() == blk.num_local();
    if (in_lanes_[j]) {
      b = typename Workspace<Scalar>::PerBlock{};  // (a reused workspace may hold another problem's)
      Eigen::VectorXd l0 = Eigen::VectorXd::Zero(blk.num_local());
      if (warm_l) l0 = warm_->local[j];
      kern_->write_local(ws_, j, l0);
      continue;
    }
    for (Mat<Scalar>* a : {&b.S, &b.Z, &b.Sinv, &b.F0, &b.Rp, &b.dS, &b.dZ, &b.dSa, &b.dZa, &b.W})
      a->setZero(n, n);  // sized once: the iterations map them as fixed-size blocks
    b.l = Eigen::VectorXd::Zero(blk.num_local());
    if (warm_l) b.l = warm_->local[j];
    b.gl.resize(blk.num_local());
  }
}

template <typename Scalar>
void InteriorPoint<Scalar>::data_norms() {
  map_.forward(Eigen::VectorXd::Zero(m_), true, ws_.u, threads_);
  double norm_f0_sq = 0, norm_c_sq = prob_.c.squaredNorm();
  std::vector<double> f0_sq(static_cast<size_t>(nb_), 0.0);
  for_batches([&](int g0, int count) { return kern_ && kern_->constant_terms(ws_, g0, count, f0_sq.data()); },
              [&](int g) {
                for (int j : prob_.group_blocks[g]) {
                  thread_local Mat<Scalar> F;
                  Mat<Scalar>& F0 = in_lanes_[j] ? F : ws_.blocks[j].F0;
                  prob_.blocks[j]->value(ws_.u[g], Eigen::VectorXd::Zero(prob_.blocks[j]->num_local()), F0);
                  f0_sq[j] = F0.squaredNorm();
                  if (in_lanes_[j]) kern_->write(ws_, j, Field::F0, F0);
                }
              });
  for (int j = 0; j < nb_; ++j) {
    norm_f0_sq += f0_sq[j];
    norm_c_sq += prob_.blocks[j]->local_cost().squaredNorm();
  }
  norm_f0_ = std::sqrt(norm_f0_sq);
  norm_c_ = std::sqrt(norm_c_sq);
  // ||F_i|| of every variable from the Schur form with S^-1 = Z = I (CSDP's starting rule).
  ws_.local_norms.assign(static_cast<size_t>(nb_), {-1.0, -1.0});
  if (prob_.assemble) {
    std::vector<char> unused(nb_, 1);
    prob_.assemble(ws_, unused, ws_.M, threads_, poll_fn_, true, nullptr);
  } else {
    for_batches([&](int g0, int count) { return prob_.batch && prob_.batch->norms(ws_, ws_.Hg, g0, count); },
                [&](int g) {
                  ws_.Hg[g].setZero();
                  for (int j : prob_.group_blocks[g]) {
                    auto& b = ws_.blocks[j];
                    const int n = prob_.blocks[j]->size();
                    thread_local Mat<Scalar> I;
                    if (I.rows() != n) I = Mat<Scalar>::Identity(n, n);
                    prob_.blocks[j]->schur(I, I, ws_.Hg[g], b.Hul, b.Hll);
                  }
                });
    map_.hessian(ws_.Hg, ws_.M, threads_);
  }
  double max_ratio = 0, max_fi = 0;
  norm_ratios(max_fi, max_ratio);
  // CSDP's rule takes the total dimension; with thousands of blocks that puts Z so far out that
  // the first iterations only shrink it (paper-size step: 30 iterations against 26, and the design's
  // warm-x starts, Z = scale S^-1, stalled a few digits short). The largest block's size is the
  // same rule for one block.
  z_scale_ = kStartScale * std::max(1.0, max_n_ * max_ratio);
  s_scale_ = kStartScale * std::max(1.0, (1 + std::max(max_fi, norm_f0_)) / std::sqrt(total_n_));
}

template <typename Scalar>
void InteriorPoint<Scalar>::norm_ratios(double& max_fi, double& max_ratio) const {
  for (int i = 0; i < m_; ++i) {
    const double fi = std::sqrt(std::max(0.0, ws_.M(i, i)));
    max_fi = std::max(max_fi, fi);
    max_ratio = std::max(max_ratio, (1 + std::abs(prob_.c(i))) / (1 + fi));
  }
  for (int j = 0; j < nb_; ++j) {
    if (const auto& ln = ws_.local_norms[static_cast<size_t>(j)]; ln[0] >= 0) {
      max_fi = std::max(max_fi, ln[0]);
      max_ratio = std::max(max_ratio, ln[1]);
      continue;
    }
    const auto& b = ws_.blocks[j];
    // (a cancelled pass leaves blocks unsized; the result is then discarded)
    const Eigen::Index nl = std::min<Eigen::Index>(b.Hll.rows(), prob_.blocks[j]->num_local());
    for (Eigen::Index s = 0; s < nl; ++s) {
      const double fi = std::sqrt(std::max(0.0, b.Hll(s, s)));
      max_fi = std::max(max_fi, fi);
      max_ratio = std::max(max_ratio, (1 + std::abs(prob_.blocks[j]->local_cost()(s))) / (1 + fi));
    }
  }
}

template <typename Scalar>
void InteriorPoint<Scalar>::start() {
  const bool warm_x = warm_ && warm_->x.size() == m_;
  map_.forward(ws_.x, true, ws_.u, threads_);
  // The batches the kernels start (cold, or warm x without warm Z: the rules in lanes), then the rest.
  std::vector<char> started(static_cast<size_t>(nbatches_), 0);
  if (kern_ && (!warm_x || warm_->Z.empty()))
    for_units([&](int unit, int, int) {
      const auto [b0, b1] = unit_batches(unit);
      for (int i = b0; i < b1; ++i) {
        const int g0 = bstart_[i], count = bstart_[i + 1] - bstart_[i];
        started[static_cast<size_t>(i)] = (warm_x ? kern_->warm_start(ws_, g0, count, s_scale_ * z_scale_ * kWarmZFactor)
                                                  : kern_->cold_start(ws_, g0, count, s_scale_, z_scale_))
                                              ? 1
                                              : 0;
      }
    });
  for_groups([&](int g) {
    if (!started[static_cast<size_t>(group_batch_[g])]) start_group(g, warm_x);
  });
}

template <typename Scalar>
void InteriorPoint<Scalar>::start_group(int g, bool warm_x) {
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    const int n = prob_.blocks[j]->size();
    thread_local Mat<Scalar> tS, tZ;
    thread_local Eigen::VectorXd tl;
    const bool lanes_j = in_lanes_[j];
    Mat<Scalar>& S = lanes_j ? tS : b.S;
    Mat<Scalar>& Z = lanes_j ? tZ : b.Z;
    if (warm_x) {
      if (lanes_j) kern_->read_local(ws_, j, tl);
      prob_.blocks[j]->value(ws_.u[g], lanes_j ? tl : b.l, S);
      hermitian_part(S);
      Eigen::SelfAdjointEigenSolver<Mat<Scalar>> eig(S, Eigen::EigenvaluesOnly);
      const double lmin = eig.eigenvalues().minCoeff();
      const double floor = kWarmFloor * (1 + eig.eigenvalues().cwiseAbs().maxCoeff());
      if (lmin < floor) S += Mat<Scalar>::Identity(n, n) * (floor - lmin);
      if (warm_ && j < static_cast<int>(warm_->Z.size()) && warm_->Z[j].rows() == n) {
        if constexpr (std::is_same_v<Scalar, double>) {
          Z = warm_->Z[j].real();
        } else {
          Z = warm_->Z[j];
        }
        Eigen::SelfAdjointEigenSolver<Mat<Scalar>> ez(Z, Eigen::EigenvaluesOnly);
        const double zmin = ez.eigenvalues().minCoeff();
        const double zfloor = kWarmFloor * (1 + ez.eigenvalues().cwiseAbs().maxCoeff());
        if (zmin < zfloor) Z += Mat<Scalar>::Identity(n, n) * (zfloor - zmin);
      } else {
        Z = S.inverse() * (s_scale_ * z_scale_ * kWarmZFactor);
      }
    } else {
      S = Mat<Scalar>::Identity(n, n) * s_scale_;
      Z = Mat<Scalar>::Identity(n, n) * z_scale_;
    }
    if (lanes_j) {
      kern_->write(ws_, j, Field::S, S);
      kern_->write(ws_, j, Field::Z, Z);
    }
  }
}

template <typename Scalar>
void InteriorPoint<Scalar>::capture(Eigen::VectorXd& x, std::vector<Eigen::VectorXd>& local,
                                    std::vector<Eigen::MatrixXcd>& Zs) {
  x = ws_.x;
  local.resize(nb_);
  Zs.resize(nb_);
  constexpr int kChunk = 256;
  parallel_for((nb_ + kChunk - 1) / kChunk, threads_, [&](int chunk, int) {
    for (int j = chunk * kChunk; j < std::min(nb_, (chunk + 1) * kChunk); ++j) {
      if (in_lanes_[j]) {
        kern_->read_local(ws_, j, local[j]);
        if constexpr (std::is_same_v<Scalar, std::complex<double>>) {
          kern_->read(ws_, j, Field::Z, Zs[j]);  // (no temporary: 15 000 blocks at the paper's size)
        } else {
          Mat<Scalar> Z;
          kern_->read(ws_, j, Field::Z, Z);
          Zs[j] = Z.template cast<std::complex<double>>();
        }
        continue;
      }
      local[j] = ws_.blocks[j].l;
      Zs[j] = ws_.blocks[j].Z.template cast<std::complex<double>>();
    }
  });
}

template <typename Scalar>
void InteriorPoint<Scalar>::finish() {
  if (pending_) {  // the loop stopped before the residual pass had applied the last update
    std::vector<char> unused(static_cast<size_t>(nb_), 1);
    map_.forward(ws_.x, true, ws_.u, threads_);  // (the fused pass forms u without writing ws.u)
    for (int i = 0; i < nbatches_; ++i) {
      if (updated_[static_cast<size_t>(i)]) continue;
      const int g0 = bstart_[i], count = bstart_[i + 1] - bstart_[i];
      if (kern_ && kern_->residual(ws_, g0, count, step_, unused)) continue;  // (its residuals unused)
      for (int g = g0; g < g0 + count; ++g) update_group(g);
    }
  }
  res_.iterations = it_;
  capture(res_.x, res_.local, res_.Z);
  res_.wall_time_s = elapsed();
  res_.newton_time_s = newton_time_;
}

#define FDTUNE_INSTANTIATE(S)                                                                                     \
  template InteriorPoint<S>::InteriorPoint(const CoreProblem<S>&, const Options&, const WarmStart*, Workspace<S>&); \
  template void InteriorPoint<S>::plan_batches();                                                                 \
  template bool InteriorPoint<S>::poll();                                                                         \
  template void InteriorPoint<S>::for_units(const std::function<void(int, int, int)>&);                           \
  template void InteriorPoint<S>::each_batch(int, const std::function<void(int, int)>&) const;                    \
  template void InteriorPoint<S>::for_batches(const std::function<bool(int, int)>&, const std::function<void(int)>&); \
  template void InteriorPoint<S>::for_groups(const std::function<void(int)>&);                                    \
  template void InteriorPoint<S>::allocate();                                                                     \
  template void InteriorPoint<S>::allocate_group(int);                                                            \
  template void InteriorPoint<S>::data_norms();                                                                   \
  template void InteriorPoint<S>::norm_ratios(double&, double&) const;                                            \
  template void InteriorPoint<S>::start();                                                                        \
  template void InteriorPoint<S>::start_group(int, bool);                                                         \
  template void InteriorPoint<S>::capture(Eigen::VectorXd&, std::vector<Eigen::VectorXd>&,                        \
                                          std::vector<Eigen::MatrixXcd>&);                                        \
  template void InteriorPoint<S>::finish();
FDTUNE_INSTANTIATE(double)
FDTUNE_INSTANTIATE(std::complex<double>)
#undef FDTUNE_INSTANTIATE

}  // namespace fdtune::sdp::detail
