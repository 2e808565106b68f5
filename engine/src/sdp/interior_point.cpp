// The interior-point iteration: infeasible primal-dual path following, HKM direction, Mehrotra
// predictor-corrector, local variables eliminated per block. This file: the loop, the residual
// pass with the stopping tests, and the Newton system. See docs/SOLVER.md.
#include "interior_point.h"

#include "block_ops.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <limits>
#include <string>

namespace fdtune::sdp::detail {

using namespace ipm_constants;

template <typename Scalar>
Result InteriorPoint<Scalar>::run() {
  allocate();
  data_norms();
  start();
  res_.status = Status::IterationLimit;
  ws_.rd.resize(m_);
  updated_.assign(static_cast<size_t>(nbatches_), 0);
  for (;; ++it_) {
    if (!poll()) {
      res_.status = Status::Cancelled;
      break;
    }
    if (elapsed() > opt_.time_limit_s) {
      res_.status = Status::TimeLimit;
      break;
    }
    if (!residuals() || !measure() || !newton_system() || !take_step()) break;
  }
  finish();
  return res_;
}

template <typename Scalar>
void InteriorPoint<Scalar>::update_group(int g) {
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    if (b.l.size() > 0) b.l += step_[0] * b.dl;
    b.S += step_[0] * b.dS;
    b.Z += step_[1] * b.dZ;
  }
}

template <typename Scalar>
void InteriorPoint<Scalar>::residual_group(int g) {
  using WS = Workspace<Scalar>;
  if (pending_) update_group(g);  // (the last iteration's update, applied in the same pass)
  ws_.gu[g].setZero();
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    const Block<Scalar>& blk = *prob_.blocks[j];
    blk.value(ws_.u[g], b.l, b.Rp);
    b.Rp -= b.S;
    hermitian_part(b.Rp);
    bool ok = false;
    with_block_ops<Scalar>(b.S.rows(), [&](auto ops) { ok = decltype(ops)::factor(b); });
    if (!ok) {
      chol_ok_[j] = 0;
      continue;
    }
    blk.adjoint(b.Z, ws_.gu[g], b.gl);
    b.rdl = blk.local_cost() - b.gl;
    auto& sums = ws_.sums[j];
    sums[WS::kCost] = blk.local_cost().dot(b.l);
    sums[WS::kF0Z] = real_trace_product(b.F0, b.Z);
    sums[WS::kRp] = b.Rp.squaredNorm();
    sums[WS::kRdl] = b.rdl.squaredNorm();
    sums[WS::kGl] = b.gl.squaredNorm();
    sums[WS::kSZ] = real_trace_product(b.S, b.Z);
  }
}

template <typename Scalar>
bool InteriorPoint<Scalar>::residuals() {
  chol_ok_.assign(static_cast<size_t>(nb_), 1);
  hll_ok_.assign(static_cast<size_t>(nb_), 1);
  // With a fused Newton assembly the residual pass runs inside it, batch by batch, right before
  // the batch's Schur pieces (which then find S^-1 and Z in cache). Not when the last iterate
  // was within kFuseNear of every tolerance: this one may stop, and its matrix would be wasted
  // (a pass like this one); the two ways give the same values.
  fused_ = static_cast<bool>(prob_.assemble);
  const bool near = it_ > 0 && res_.gap <= kFuseNear * opt_.gap_tolerance &&
                    res_.primal_residual <= kFuseNear * opt_.feasibility_tolerance &&
                    res_.dual_residual <= kFuseNear * dres_tolerance_;
  fuse_residual_ = fused_ && !near;
  fused_time_ = 0;
  if (fuse_residual_) {
    const auto tf = Clock::now();
    const FusedResidual fr{pending_ ? step_ : nullptr, &chol_ok_, &updated_, &ws_.grad, &ws_.rhs_fused, &ws_.x};
    prob_.assemble(ws_, hll_ok_, ws_.M, threads_, poll_fn_, false, &fr);
    fused_time_ = std::chrono::duration<double>(Clock::now() - tf).count();
  } else {
    map_.forward(ws_.x, true, ws_.u, threads_);
    for_units([&](int unit, int, int) {
      each_batch(unit, [&](int g0, int count) {
        if (prob_.batch && prob_.batch->residual(ws_, g0, count, pending_ ? step_ : nullptr, chol_ok_)) return;
        for (int g = g0; g < g0 + count; ++g) residual_group(g);
      });
      const auto [b0, b1] = unit_batches(unit);
      std::fill(updated_.begin() + b0, updated_.begin() + b1, 1);
    });
  }
  if (cancelled_) {
    res_.status = Status::Cancelled;
    return false;
  }
  pending_ = false;
  if (std::find(chol_ok_.begin(), chol_ok_.end(), 0) != chol_ok_.end()) {
    res_.status = Status::NumericalTrouble;
    res_.message = "iterate left the cone (Cholesky of S or Z failed)";
    return false;
  }
  if (!fuse_residual_) map_.adjoint(ws_.gu, ws_.grad, threads_);  // 𝒜*(Z), shared part (the fused pass forms it)
  return true;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::measure() {
  using WS = Workspace<Scalar>;
  ws_.rd = prob_.c - ws_.grad;
  double pobj = prob_.c.dot(ws_.x) + prob_.offset, dobj_raw = 0, rp_sq = 0, rd_sq = ws_.rd.squaredNorm(), sz = 0;
  double az_sq = ws_.grad.squaredNorm();
  {
    std::array<double, 6> q{};
    for (int j = 0; j < nb_; ++j)
      for (int k = 0; k < 6; ++k) q[k] += ws_.sums[j][k];
    pobj += q[WS::kCost];
    dobj_raw -= q[WS::kF0Z];
    rp_sq += q[WS::kRp];
    rd_sq += q[WS::kRdl];
    az_sq += q[WS::kGl];
    sz += q[WS::kSZ];
  }
  if (cancelled_) {  // the sums above are partial
    res_.status = Status::Cancelled;
    return false;
  }
  const double dobj = dobj_raw + prob_.offset;
  const double mu = sz / total_n_;
  const double pres = std::sqrt(rp_sq) / (1 + norm_f0_);
  const double dres = std::sqrt(rd_sq) / (1 + norm_c_);
  const double gap = std::abs(pobj - dobj) / (1 + std::abs(pobj) + std::abs(dobj));
  mu_ = mu;
  res_.objective = pobj;
  res_.dual_objective = dobj;
  res_.primal_residual = pres;
  res_.dual_residual = dres;
  res_.gap = gap;
  if (!std::isfinite(pobj) || !std::isfinite(dobj) || !std::isfinite(mu)) {
    res_.status = Status::NumericalTrouble;
    res_.message = "non-finite iterate";
    return false;
  }
  if (it_ > 0 && opt_.progress) {
    IterationInfo info{it_, pobj, dobj, pres, dres, gap, mu, ap_, ad_, elapsed()};
    opt_.progress(info);
  }
  if (gap <= opt_.gap_tolerance && pres <= opt_.feasibility_tolerance && dres <= dres_tolerance_) {
    res_.status = Status::Optimal;
    return false;
  }
  if (dobj_raw > 0 && std::sqrt(az_sq) / dobj_raw <= opt_.infeasibility_tolerance) {
    res_.status = Status::Infeasible;
    res_.message = "dual certificate: |A*(Z)| / -tr(F0 Z) = " + std::to_string(std::sqrt(az_sq) / dobj_raw);
    return false;
  }
  const double t = -(pobj - prob_.offset);
  if (t > 0 && (std::sqrt(rp_sq) + norm_f0_) / t <= opt_.infeasibility_tolerance) {
    res_.status = Status::Unbounded;
    res_.message = "primal ray: objective decreases without bound";
    return false;
  }
  if (it_ >= opt_.max_iterations) {
    res_.status = Status::IterationLimit;
    return false;
  }
  if (opt_.snapshot_gap > 0 && res_.snapshot.x.size() == 0 && std::max({gap, pres, dres}) <= opt_.snapshot_gap)
    capture(res_.snapshot.x, res_.snapshot.local, res_.snapshot.Z);
  // (the infeasibility certificate ratio as well: an infeasible run converges in that alone)
  const double cert = dobj_raw > 0 ? std::sqrt(az_sq) / dobj_raw : std::numeric_limits<double>::infinity();
  if (stalled(gap, pres, dres, mu, cert)) {
    res_.status = Status::NumericalTrouble;
    res_.message = "no progress in " + std::to_string(kStallWindow) + " iterations (last steps " + std::to_string(ap_) +
                   ", " + std::to_string(ad_) + ")";
    return false;
  }
  return true;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::stalled(double gap, double pres, double dres, double mu, double cert) {
  // Stall: in kStallWindow iterations none of the gap, the residuals still above their
  // tolerance and μ improved by 10 % on its best value (e.g. a dual step collapsed to ~1e-16
  // while the primal takes full but empty steps). Stop instead of running to the limit.
  const double vals[5] = {gap, pres, dres, mu, cert};
  const double tols[5] = {opt_.gap_tolerance, opt_.feasibility_tolerance, dres_tolerance_, 0.0,
                          opt_.infeasibility_tolerance};
  bool progress = it_ == 0;
  for (int q = 0; q < 5; ++q) {
    if (vals[q] > tols[q] && vals[q] < kProgressFactor * best_vals_[q]) progress = true;
    best_vals_[q] = std::min(best_vals_[q], vals[q]);
  }
  if (progress) {
    last_progress_ = it_;
    return false;
  }
  return it_ - last_progress_ >= kStallWindow;
}

template <typename Scalar>
void InteriorPoint<Scalar>::schur_group(int g) {
  ws_.Hg[g].setZero();
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    prob_.blocks[j]->schur(b.Sinv, b.Z, ws_.Hg[g], b.Hul, b.Hll);
    if (b.Hll.rows() > 0) {
      Eigen::LLT<Eigen::MatrixXd> llt(b.Hll);
      if (llt.info() != Eigen::Success) {
        hll_ok_[j] = 0;
        continue;
      }
      b.HllL = llt.matrixL();
      b.HllInvHlu = b.Hul.transpose();
      solve_hll(b, b.HllInvHlu);
      mul_sub(ws_.Hg[g], b.Hul, b.HllInvHlu);
    }
  }
}

template <typename Scalar>
bool InteriorPoint<Scalar>::newton_system() {
  const auto tn = Clock::now();
  newton_time_ += fused_time_;
  if (fused_ && !fuse_residual_) prob_.assemble(ws_, hll_ok_, ws_.M, threads_, poll_fn_, false, nullptr);
  if (!fused_)
    for_batches([&](int g0, int count) { return prob_.batch && prob_.batch->schur(ws_, ws_.Hg, g0, count, hll_ok_); },
                [&](int g) { schur_group(g); });
  if (cancelled_) {
    res_.status = Status::Cancelled;
    return false;
  }
  if (std::find(hll_ok_.begin(), hll_ok_.end(), 0) != hll_ok_.end()) {
    res_.status = Status::NumericalTrouble;
    res_.message = "local Schur block not positive definite";
    return false;
  }
  if (!fused_) map_.hessian(ws_.Hg, ws_.M, threads_);
  if (!factor_newton()) return false;
  newton_time_ += std::chrono::duration<double>(Clock::now() - tn).count();
  return true;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::factor_newton() {
  newton_recovered_ = false;
  if (m_ == 0) return true;
  ws_.M_llt.compute(ws_.M);
  if (ws_.M_llt.info() == Eigen::Success || recover_newton()) return true;
  res_.status = Status::NumericalTrouble;
  res_.message = "Newton matrix not positive definite";
  return false;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::recover_newton() {
  const Eigen::VectorXd d = ws_.M.diagonal();
  if (!d.allFinite() || !(d.minCoeff() > 0)) return false;
  newton_scale_ = d.cwiseSqrt().cwiseInverse();
  Eigen::MatrixXd Ms = newton_scale_.asDiagonal() * ws_.M * newton_scale_.asDiagonal();
  double applied = 0;
  for (const double shift : kRecoveryShifts) {
    Ms.diagonal().array() += shift - applied;
    applied = shift;
    ws_.M_llt.compute(Ms);
    if (ws_.M_llt.info() == Eigen::Success) {
      newton_recovered_ = true;
      return true;
    }
  }
  return false;
}

template <typename Scalar>
Eigen::VectorXd InteriorPoint<Scalar>::solve_newton(const Eigen::VectorXd& r) const {
  if (!newton_recovered_) return ws_.M_llt.solve(r);
  const auto& D = newton_scale_;
  Eigen::VectorXd x = D.cwiseProduct(ws_.M_llt.solve(D.cwiseProduct(r)));
  Eigen::VectorXd e = r - ws_.M.template selfadjointView<Eigen::Lower>() * x;
  double norm = e.norm();
  for (int k = 0; k < kRefineSteps && norm > 0; ++k) {
    const Eigen::VectorXd x1 = x + D.cwiseProduct(ws_.M_llt.solve(D.cwiseProduct(e)));
    const Eigen::VectorXd e1 = r - ws_.M.template selfadjointView<Eigen::Lower>() * x1;
    const double n1 = e1.norm();
    if (!(n1 < norm)) break;
    x = x1;
    e = e1;
    const bool slow = n1 > kRefineGain * norm;
    norm = n1;
    if (slow) break;
  }
  return x;
}

#define FDTUNE_INSTANTIATE(S)                                                                  \
  template Result InteriorPoint<S>::run();                                                     \
  template void InteriorPoint<S>::update_group(int);                                           \
  template void InteriorPoint<S>::residual_group(int);                                         \
  template bool InteriorPoint<S>::residuals();                                                 \
  template bool InteriorPoint<S>::measure();                                                   \
  template bool InteriorPoint<S>::stalled(double, double, double, double, double);             \
  template void InteriorPoint<S>::schur_group(int);                                            \
  template bool InteriorPoint<S>::newton_system();                                             \
  template bool InteriorPoint<S>::factor_newton();                                            \
  template bool InteriorPoint<S>::recover_newton();                                           \
  template Eigen::VectorXd InteriorPoint<S>::solve_newton(const Eigen::VectorXd&) const;
FDTUNE_INSTANTIATE(double)
FDTUNE_INSTANTIATE(std::complex<double>)
#undef FDTUNE_INSTANTIATE

}  // namespace fdtune::sdp::detail
