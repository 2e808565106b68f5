// The interior-point iteration's direction (predictor and corrector), step lengths and
// centrality correction. See docs/SOLVER.md.
#include "interior_point.h"

#include "block_ops.h"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <complex>

namespace fdtune::sdp::detail {

using namespace ipm_constants;

template <typename Scalar>
bool InteriorPoint<Scalar>::take_step() {
  using WS = Workspace<Scalar>;
  direction(true, 0.0);
  double app, adp;
  back_steps(true, 0.0, 1.0, app, adp);
  double sz_aff = 0;
  for (int j = 0; j < nb_; ++j) {
    if (!in_lanes_[j]) {  // (the lane store keeps no predictor copy: its corrector runs on W')
      auto& b = ws_.blocks[j];
      b.dSa.swap(b.dS);  // keep the predictor (no copy: the corrector overwrites dS, dZ)
      b.dZa.swap(b.dZ);
    }
    // tr((S + a dS)(Z + d dZ)) expanded
    const auto& sums = ws_.sums[j];
    const auto& aff = ws_.aff[j];
    sz_aff += sums[WS::kSZ] + adp * aff[0] + app * aff[1] + app * adp * aff[2];
  }
  const double mu_aff = std::max(0.0, sz_aff / total_n_);
  double sigma = std::pow(std::min(1.0, mu_aff / mu_), 3);
  sigma = std::clamp(sigma, 0.0, 1.0);
  direction(false, sigma * mu_);
  std::vector<int> candidates;
  back_steps(false, sigma * mu_, 1.0 / opt_.step_fraction, ap_, ad_, opt_.centrality_correction ? &candidates : nullptr);
  if (opt_.centrality_correction && !cancelled_ && std::min(ap_, ad_) * opt_.step_fraction < kCorrectBelow &&
      static_cast<int>(candidates.size()) <= std::max(kCorrectFew, nb_ / kCorrectShare))
    correct(sigma * mu_, candidates, ap_, ad_);
  if (cancelled_) {
    res_.status = Status::Cancelled;
    return false;
  }
  ap_ = std::min(1.0, opt_.step_fraction * ap_);
  ad_ = std::min(1.0, opt_.step_fraction * ad_);
  if (!(ap_ > kCollapsedStep) && !(ad_ > kCollapsedStep)) {
    if (++bad_steps_ >= kCollapsedRuns) {
      res_.status = Status::NumericalTrouble;
      res_.message = "steps collapsed";
      return false;
    }
  } else {
    bad_steps_ = 0;
  }
  ws_.x += ap_ * ws_.dx;
  pending_ = true;
  step_[0] = ap_;
  step_[1] = ad_;
  std::fill(updated_.begin(), updated_.end(), 0);
  return true;
}

template <typename Scalar>
void InteriorPoint<Scalar>::forward_dx() {
  // du from dx for the back substitutions (the kernels' own when the problem has them).
  if (prob_.forward_direction) prob_.forward_direction(ws_.dx);
  else map_.forward(ws_.dx, false, ws_.du, threads_);
}

template <typename Scalar>
void InteriorPoint<Scalar>::direction_group(int g, bool predictor, double target) {
  ws_.rg[g].setZero();
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    const Block<Scalar>& blk = *prob_.blocks[j];
    // W = T - S^-1 Rp Z with T = target S^-1 - Z [- S^-1 dSa dZa]
    with_block_ops<Scalar>(b.S.rows(), [&](auto ops) { decltype(ops)::target_minus(b, b.Rp, target, predictor, b.W); });
    blk.adjoint(b.W, ws_.rg[g], b.gl);
    b.rl = b.gl - b.rdl;
    if (b.rl.size() > 0) {
      b.yl = b.rl;
      solve_hll(b, b.yl);
      mul_sub(ws_.rg[g], b.Hul, b.yl);
    }
  }
}

template <typename Scalar>
void InteriorPoint<Scalar>::direction(bool predictor, double target) {
  if (!(predictor && fused_))  // (the fused assembly formed the predictor's first half)
    for_batches(
        [&](int g0, int count) {
          return prob_.batch && prob_.batch->direction_rhs(ws_, ws_.rg, g0, count, predictor, target);
        },
        [&](int g) { direction_group(g, predictor, target); });
  if (predictor && fuse_residual_) ws_.rhs = ws_.rhs_fused;  // (the fused pass formed it)
  else if (!predictor && prob_.corrector_rhs) prob_.corrector_rhs(target, ws_.rhs, threads_);
  else map_.adjoint(ws_.rg, ws_.rhs, threads_);
  ws_.rhs -= ws_.rd;
  ws_.dx = m_ > 0 ? solve_newton(ws_.rhs) : Eigen::VectorXd();
  forward_dx();
}

template <typename Scalar>
void InteriorPoint<Scalar>::back_group(int g, bool predictor) {
  for (int j : prob_.group_blocks[g]) {
    auto& b = ws_.blocks[j];
    const Block<Scalar>& blk = *prob_.blocks[j];
    if (b.rl.size() > 0) {
      b.dl = b.yl;
      mul_sub(b.dl, b.HllInvHlu, ws_.du[g]);
    } else {
      b.dl.resize(0);
    }
    // dS = A + Rp, A = the linear part at (du, dl); dZ = herm(T - S^-1 dS Z) = herm(W - S^-1 A Z)
    blk.apply(ws_.du[g], b.dl, b.dS);
    with_block_ops<Scalar>(b.S.rows(), [&](auto ops) { decltype(ops)::w_minus(b, b.dS, b.dZ); });
    b.dS += b.Rp;
    hermitian_part(b.dZ);
    if (predictor)
      ws_.aff[j] = {real_trace_product(b.S, b.dZ), real_trace_product(b.dS, b.Z), real_trace_product(b.dS, b.dZ)};
  }
}

template <typename Scalar>
bool InteriorPoint<Scalar>::back_batch(int g0, int count, bool predictor, double target, const StepTest* test) {
  if (prob_.batch && prob_.batch->direction_back(ws_, ws_.du, g0, count, predictor, target, test)) return true;
  for (int g = g0; g < g0 + count; ++g) back_group(g, predictor);
  return false;
}

template <typename Scalar>
bool InteriorPoint<Scalar>::limit(int j, bool dual, double& a) {
  const auto& b = ws_.blocks[j];
  thread_local Mat<Scalar> tA, tD;
  if (in_lanes_[j]) {
    kern_->read(ws_, j, dual ? Field::Z : Field::S, tA);
    kern_->read(ws_, j, dual ? Field::dZ : Field::dS, tD);
  }
  const Mat<Scalar>& A = in_lanes_[j] ? tA : dual ? b.Z : b.S;
  const Mat<Scalar>& D = in_lanes_[j] ? tD : dual ? b.dZ : b.dS;
  bool lowered = false;
  with_block_ops<Scalar>(prob_.blocks[j]->size(), [&](auto ops) {
    using Ops = decltype(ops);
    if (Ops::definite_at(A, D, a)) return;
    n_exact_.fetch_add(1, std::memory_order_relaxed);
    const double e = Ops::max_step(A, D);
    if (e < a) {
      a = e;
      lowered = true;
    }
  });
  return lowered;
}

template <typename Scalar>
void InteriorPoint<Scalar>::form(int j, bool predictor, double target) {
  const int i = group_batch_[block_group_[j]];
  if (std::find(formed_.begin(), formed_.end(), i) != formed_.end()) return;
  formed_.push_back(i);
  back_batch(bstart_[i], bstart_[i + 1] - bstart_[i], predictor, target, nullptr);
}

template <typename Scalar>
void InteriorPoint<Scalar>::take_min(const std::vector<double>& ap_t, const std::vector<int>& jp_t,
                                     const std::vector<double>& ad_t, const std::vector<int>& jd_t) {
  for (size_t t = 0; t < ap_t.size(); ++t) {
    if (ap_t[t] < start_p_) {
      start_p_ = ap_t[t];
      limiting_p_ = jp_t[t];
    }
    if (ad_t[t] < start_d_) {
      start_d_ = ad_t[t];
      limiting_d_ = jd_t[t];
    }
  }
}

// The second half of the direction and the step lengths, in one pass over the blocks:
// min(cap, largest step to the boundary) over the blocks. A block whose S + a dS passes a
// Cholesky test cannot lower the minimum below a (S + α dS ≻ 0 on [0, a] by convexity), so
// only blocks that fail it get the exact eigenvalue computation. Every work unit starts at
// the smallest exact step of the blocks that limited the previous call and the previous call
// of the same kind (they usually limit again; their batches' directions are formed first),
// or of a pilot sample when that start did poorly last time, so few blocks fail; the minimum
// is the exact value of the limiting block, and the units (fixed) and their start do not
// depend on the thread count.
template <typename Scalar>
void InteriorPoint<Scalar>::back_steps(bool predictor, double target, double cap, double& alpha_p, double& alpha_d,
                                       std::vector<int>* below) {
  n_exact_.store(0);
  formed_.clear();
  if (limiting_p_ >= 0) form(limiting_p_, predictor, target);
  if (limiting_d_ >= 0) form(limiting_d_, predictor, target);
  start_p_ = cap;
  start_d_ = cap;
  if (limiting_p_ >= 0) limit(limiting_p_, false, start_p_);
  if (limiting_d_ >= 0) limit(limiting_d_, true, start_d_);
  // Correction candidates: the blocks that fail at the starting steps plus kCorrectBy /
  // step_fraction, which bound correct's aspired steps from above (the same levels for every
  // unit and either path, so the same candidates).
  aspire_p_ = std::min(cap, start_p_ + kCorrectBy / opt_.step_fraction);
  aspire_d_ = std::min(cap, start_d_ + kCorrectBy / opt_.step_fraction);
  const int kind = predictor ? 0 : 1;
  // The blocks that limited the last test of the same kind (the corrector's often differ from
  // the predictor's) lower the start when they are below it.
  for (const bool dual : {false, true}) {
    const int j = kind_limiting_[kind][dual ? 1 : 0];
    if (j < 0 || j == (dual ? limiting_d_ : limiting_p_)) continue;
    form(j, predictor, target);
    if (limit(j, dual, dual ? start_d_ : start_p_)) (dual ? limiting_d_ : limiting_p_) = j;
  }
  // A pilot when the previous limiting block is a poor start (none yet, or the last such test
  // computed more exact steps than there are units: each unit then finds its own minimum first).
  if (limiting_p_ < 0 || exact_steps_[kind] < 0 || exact_steps_[kind] > units_) pilot_steps(predictor, target);
  unit_steps(predictor, target, below);
  exact_steps_[kind] = n_exact_.load();
  alpha_p = start_p_;
  alpha_d = start_d_;
  kind_limiting_[kind][0] = limiting_p_;
  kind_limiting_[kind][1] = limiting_d_;
}

template <typename Scalar>
void InteriorPoint<Scalar>::pilot_steps(bool predictor, double target) {
  // The exact steps of kPilotBatches batches spread over the problem, in parallel, their minimum
  // the units' start. The minimum over all blocks is the same, so are the iterates.
  const int npilot = std::min(kPilotBatches, nbatches_ / 4);
  if (npilot < 2) return;
  std::vector<double> pp(npilot, start_p_), pd(npilot, start_d_);
  std::vector<int> qp(npilot, limiting_p_), qd(npilot, limiting_d_);
  parallel_for(npilot, threads_, [&](int s, int) {
    const int i = static_cast<int>((static_cast<long long>(2 * s + 1) * nbatches_) / (2 * npilot));
    back_batch(bstart_[i], bstart_[i + 1] - bstart_[i], predictor, target, nullptr);  // (no test: the pass redoes it)
    for (const bool dual : {false, true})
      for (int g = bstart_[i]; g < bstart_[i + 1]; ++g)
        for (int j : prob_.group_blocks[g])
          if (limit(j, dual, dual ? pd[s] : pp[s])) (dual ? qd[s] : qp[s]) = j;
  });
  take_min(pp, qp, pd, qd);
}

template <typename Scalar>
void InteriorPoint<Scalar>::below_group(int g0, int count, std::vector<int>& below) const {
  for (int g = g0; g < g0 + count; ++g)
    for (int j : prob_.group_blocks[g]) {
      const auto& b = ws_.blocks[j];
      with_block_ops<Scalar>(prob_.blocks[j]->size(), [&](auto ops) {
        using Ops = decltype(ops);
        if (!Ops::definite_at(b.S, b.dS, aspire_p_) || !Ops::definite_at(b.Z, b.dZ, aspire_d_)) below.push_back(j);
      });
    }
}

template <typename Scalar>
void InteriorPoint<Scalar>::unit_steps(bool predictor, double target, std::vector<int>* below) {
  std::vector<double> sp(units_, start_p_), sd(units_, start_d_);
  std::vector<int> jp(units_, limiting_p_), jd(units_, limiting_d_);
  std::vector<std::vector<int>> below_u(below ? units_ : 0);
  for_units([&](int unit, int, int) {
    double ap_u = start_p_, ad_u = start_d_;
    int jp_u = limiting_p_, jd_u = limiting_d_;
    std::vector<int> fail_p, fail_d, below_b;
    each_batch(unit, [&](int g0, int count) {
      // A batch tests its lanes at the batch's starting a; a lane that failed is tested again
      // at the (possibly lowered) current a before its exact step is computed.
      const StepTest test{ap_u, ad_u, &fail_p, &fail_d, aspire_p_, aspire_d_, below ? &below_b : nullptr};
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
          for (int j : prob_.group_blocks[g])
            if (limit(j, dual, dual ? ad_u : ap_u)) (dual ? jd_u : jp_u) = j;
      if (below) below_group(g0, count, below_u[unit]);
    });
    sp[unit] = ap_u;
    sd[unit] = ad_u;
    jp[unit] = jp_u;
    jd[unit] = jd_u;
  });
  if (below) {
    below->clear();
    for (const std::vector<int>& v : below_u) below->insert(below->end(), v.begin(), v.end());
  }
  take_min(sp, jp, sd, jd);
}

template <typename Scalar>
void InteriorPoint<Scalar>::keep_direction(bool save) {
  // The lane store's by the kernels, the other blocks' in their own kept_* copies.
  if (kern_) kern_->keep_direction(ws_, ws_.kept_direction, save, threads_);
  for_groups([&](int g) {
    for (int j : prob_.group_blocks[g]) {
      if (in_lanes_[j]) continue;
      auto& b = ws_.blocks[j];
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
}

template <typename Scalar>
void InteriorPoint<Scalar>::correction_terms(double target, const std::vector<int>& cand, double alpha_p,
                                             double alpha_d, std::vector<Mat<Scalar>>& Wc, std::vector<char>& use) {
  const double at = std::min(1.0, opt_.step_fraction * alpha_p + kCorrectBy);
  const double dt = std::min(1.0, opt_.step_fraction * alpha_d + kCorrectBy);
  const double lo = kCorrectMin * target, hi = kCorrectMax * target;
  const int nc = static_cast<int>(cand.size());
  Wc.assign(cand.size(), Mat<Scalar>());
  use.assign(cand.size(), 0);
  parallel_for((nc + 31) / 32, threads_, [&](int chunk, int) {
    for (int c = chunk * 32; c < std::min(nc, chunk * 32 + 32); ++c) {
      const int j = cand[static_cast<size_t>(c)];
      Mat<Scalar> S, Z, dS, dZ;
      if (in_lanes_[j]) {
        kern_->read(ws_, j, Field::S, S);
        kern_->read(ws_, j, Field::Z, Z);
        kern_->read(ws_, j, Field::dS, dS);
        kern_->read(ws_, j, Field::dZ, dZ);
      } else {
        const auto& b = ws_.blocks[j];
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
}

template <typename Scalar>
void InteriorPoint<Scalar>::apply_correction(int j, const Mat<Scalar>& W, Eigen::VectorXd* r) {
  Eigen::VectorXd rj;
  if (in_lanes_[j]) {
    kern_->correct(ws_, j, W, rj);
  } else {
    auto& b = ws_.blocks[j];
    b.W += W;
    rj = Eigen::VectorXd::Zero(ws_.rg[block_group_[j]].size());
    Eigen::VectorXd gl;
    prob_.blocks[j]->adjoint(W, rj, gl);
    if (gl.size() > 0) {
      b.rl += gl;
      solve_hll(b, gl);
      b.yl += gl;
      mul_sub(rj, b.Hul, gl);
    }
  }
  if (r) *r += rj;
}

// Centrality correction (Gondzio's, for HKM): when the corrector's step is short, the few
// blocks that cannot take the aspired step α̃ = min(1, α + kCorrectBy) get a corrected target:
// at the trial point (S̃, Z̃) = (S + α̃_p dS, Z + α̃_d dZ) the eigenvalues λ of S̃ Z̃ (of
// L^H Z̃ L = Q Λ Q^H with S̃ = L L^H, or mirrored through Z̃'s factor when S̃ is not
// definite) are moved into [β_min, β_max] μ_t (μ_t the corrector's target), the change
// R = L Q (Λ_t − Λ) Q^H L^-1 enters as W += S^-1 R, and the direction is solved again
// with the same Newton matrix (its right-hand side only from those blocks) and its
// second half redone over all blocks. Kept if the steps' sum grows, else undone.
template <typename Scalar>
void InteriorPoint<Scalar>::correct(double target, const std::vector<int>& cand, double& alpha_p, double& alpha_d) {
  std::vector<Mat<Scalar>> Wc;
  std::vector<char> use;
  correction_terms(target, cand, alpha_p, alpha_d, Wc, use);
  const int nc = static_cast<int>(cand.size());
  // (in block order, serially: blocks of one batch share its lanes)
  if (rgc_.size() != ws_.rg.size()) {
    rgc_.resize(ws_.rg.size());
    for (size_t g = 0; g < rgc_.size(); ++g) rgc_[g] = Eigen::VectorXd::Zero(ws_.rg[g].size());
  }
  int n_used = 0;
  for (int c = 0; c < nc; ++c)
    if (use[static_cast<size_t>(c)]) {
      const int j = cand[static_cast<size_t>(c)];
      apply_correction(j, Wc[static_cast<size_t>(c)], &rgc_[block_group_[j]]);
      ++n_used;
    }
  if (n_used == 0) return;
  keep_direction(true);  // (copied back if the correction does not pay)
  const int limiting_p0 = limiting_p_, limiting_d0 = limiting_d_;
  Eigen::VectorXd rhs_c;
  map_.adjoint(rgc_, rhs_c, threads_);
  for (int c = 0; c < nc; ++c) rgc_[block_group_[cand[static_cast<size_t>(c)]]].setZero();
  const Eigen::VectorXd dx0 = ws_.dx;
  ws_.dx += solve_newton(rhs_c);
  forward_dx();
  double ap2 = 0, ad2 = 0;
  back_steps(false, target, 1.0 / opt_.step_fraction, ap2, ad2);
  if (ap2 + ad2 > alpha_p + alpha_d) {
    alpha_p = ap2;
    alpha_d = ad2;
    ++res_.corrections;
    return;
  }
  for (int c = 0; c < nc; ++c)
    if (use[static_cast<size_t>(c)]) apply_correction(cand[static_cast<size_t>(c)], -Wc[static_cast<size_t>(c)], nullptr);
  ws_.dx = dx0;
  forward_dx();
  keep_direction(false);
  limiting_p_ = limiting_p0;  // (alpha_p, alpha_d: unchanged)
  limiting_d_ = limiting_d0;
}

#define FDTUNE_INSTANTIATE(S)                                                                                      \
  template bool InteriorPoint<S>::take_step();                                                                     \
  template void InteriorPoint<S>::forward_dx();                                                                    \
  template void InteriorPoint<S>::direction_group(int, bool, double);                                              \
  template void InteriorPoint<S>::direction(bool, double);                                                         \
  template void InteriorPoint<S>::back_group(int, bool);                                                           \
  template bool InteriorPoint<S>::back_batch(int, int, bool, double, const StepTest*);                             \
  template bool InteriorPoint<S>::limit(int, bool, double&);                                                       \
  template void InteriorPoint<S>::form(int, bool, double);                                                         \
  template void InteriorPoint<S>::take_min(const std::vector<double>&, const std::vector<int>&,                    \
                                           const std::vector<double>&, const std::vector<int>&);                   \
  template void InteriorPoint<S>::back_steps(bool, double, double, double&, double&, std::vector<int>*);           \
  template void InteriorPoint<S>::pilot_steps(bool, double);                                                       \
  template void InteriorPoint<S>::below_group(int, int, std::vector<int>&) const;                                  \
  template void InteriorPoint<S>::unit_steps(bool, double, std::vector<int>*);                                     \
  template void InteriorPoint<S>::keep_direction(bool);                                                            \
  template void InteriorPoint<S>::correction_terms(double, const std::vector<int>&, double, double,                \
                                                   std::vector<Mat<S>>&, std::vector<char>&);                      \
  template void InteriorPoint<S>::apply_correction(int, const Mat<S>&, Eigen::VectorXd*);                          \
  template void InteriorPoint<S>::correct(double, const std::vector<int>&, double&, double&);
FDTUNE_INSTANTIATE(double)
FDTUNE_INSTANTIATE(std::complex<double>)
#undef FDTUNE_INSTANTIATE

}  // namespace fdtune::sdp::detail
