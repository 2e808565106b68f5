// Interior-point core: infeasible primal-dual path following, HKM direction, Mehrotra
// predictor-corrector, local variables eliminated per block. See docs/SOLVER.md.
#include "ipm_core.h"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <complex>
#include <limits>
#include <thread>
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

namespace detail {

void parallel_for(int units, int threads, const std::function<void(int, int)>& fn) {
  if (units <= 0) return;
  const int workers = std::max(1, std::min(threads, units));
  if (workers == 1) {
    for (int i = 0; i < units; ++i) fn(i, 0);
    return;
  }
  std::atomic<int> next{0};
  auto worker = [&](int w) {
    for (int i = next.fetch_add(1); i < units; i = next.fetch_add(1)) fn(i, w);
  };
  std::vector<std::thread> pool;
  pool.reserve(workers - 1);
  for (int t = 1; t < workers; ++t) pool.emplace_back(worker, t);
  worker(0);
  for (std::thread& t : pool) t.join();
}

namespace {

using Clock = std::chrono::steady_clock;

double real_trace_product(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a.array() * b.transpose().array()).sum();
}
double real_trace_product(const Eigen::MatrixXcd& a, const Eigen::MatrixXcd& b) {
  return (a.array() * b.transpose().array()).sum().real();
}

template <typename Scalar>
void hermitian_part(Mat<Scalar>& a) {
  const Mat<Scalar> h = (a + a.adjoint()) * 0.5;
  a = h;
}

/// Largest α ≤ ∞ with L L^H + α D ⪰ 0, from the smallest eigenvalue of L^-1 D L^-H.
template <typename Scalar>
double max_step(const Mat<Scalar>& L, const Mat<Scalar>& D, Mat<Scalar>& tmp) {
  tmp = L.template triangularView<Eigen::Lower>().solve(D);
  tmp = L.template triangularView<Eigen::Lower>().solve(tmp.adjoint().eval());
  hermitian_part(tmp);
  Eigen::SelfAdjointEigenSolver<Mat<Scalar>> eig(tmp, Eigen::EigenvaluesOnly);
  const double lmin = eig.eigenvalues().minCoeff();
  if (!std::isfinite(lmin)) return 0.0;
  return lmin < 0 ? -1.0 / lmin : std::numeric_limits<double>::infinity();
}

constexpr int kChunk = 16;  // groups per work unit (fixed: determinism does not depend on threads)

}  // namespace

template <typename Scalar>
Result run_ipm(const CoreProblem<Scalar>& prob, const Options& opt, const WarmStart* warm, Workspace<Scalar>& ws) {
  const auto t0 = Clock::now();
  auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  const CoordinateMap& map = *prob.map;
  const int m = map.num_shared();
  const int nb = static_cast<int>(prob.blocks.size());
  const int ng = map.num_groups();
  const int units = (ng + kChunk - 1) / kChunk;
  const int threads = std::max(1, opt.threads);
  double newton_time = 0;
  std::atomic<bool> cancelled{false};
  auto poll = [&] {
    if (opt.cancel && opt.cancel->load(std::memory_order_relaxed)) cancelled.store(true);
    return !cancelled.load(std::memory_order_relaxed);
  };
  auto for_groups = [&](const std::function<void(int)>& per_group) {
    parallel_for(units, threads, [&](int unit, int) {
      if (!poll()) return;
      const int end = std::min(ng, (unit + 1) * kChunk);
      for (int g = unit * kChunk; g < end; ++g) per_group(g);
    });
  };

  // ---- allocate -------------------------------------------------------------------------
  ws.blocks.resize(nb);
  ws.u.resize(ng);
  ws.du.resize(ng);
  ws.gu.resize(ng);
  ws.rg.resize(ng);
  ws.Hg.resize(ng);
  for (int g = 0; g < ng; ++g) {
    const int p = map.group_dim(g);
    ws.gu[g].resize(p);
    ws.rg[g].resize(p);
    ws.Hg[g].resize(p, p);
  }
  double total_n = 0;
  for (int j = 0; j < nb; ++j) {
    const Block<Scalar>& blk = *prob.blocks[j];
    auto& b = ws.blocks[j];
    const int n = blk.size();
    total_n += n;
    b.l = Eigen::VectorXd::Zero(blk.num_local());
    if (warm && j < static_cast<int>(warm->local.size()) && warm->local[j].size() == blk.num_local())
      b.l = warm->local[j];
    b.gl.resize(blk.num_local());
  }
  ws.x = Eigen::VectorXd::Zero(m);
  if (warm && warm->x.size() == m) ws.x = warm->x;

  // ---- constant terms and data norms ------------------------------------------------------
  map.forward(Eigen::VectorXd::Zero(m), true, ws.u, threads);
  double norm_f0_sq = 0, norm_c_sq = prob.c.squaredNorm();
  for_groups([&](int g) {
    for (int j : prob.group_blocks[g]) {
      auto& b = ws.blocks[j];
      prob.blocks[j]->value(ws.u[g], Eigen::VectorXd::Zero(prob.blocks[j]->num_local()), b.F0);
    }
  });
  for (int j = 0; j < nb; ++j) {
    norm_f0_sq += ws.blocks[j].F0.squaredNorm();
    norm_c_sq += prob.blocks[j]->local_cost().squaredNorm();
  }
  const double norm_f0 = std::sqrt(norm_f0_sq), norm_c = std::sqrt(norm_c_sq);
  // ||F_i|| of every variable from the Schur form with S^-1 = Z = I (CSDP's starting rule).
  double max_ratio = 0, max_fi = 0;
  {
    for_groups([&](int g) {
      ws.Hg[g].setZero();
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        const int n = prob.blocks[j]->size();
        const Mat<Scalar> I = Mat<Scalar>::Identity(n, n);
        prob.blocks[j]->schur(I, I, ws.Hg[g], b.Hul, b.Hll);
      }
    });
    map.hessian(ws.Hg, ws.M, threads);
    for (int i = 0; i < m; ++i) {
      const double fi = std::sqrt(std::max(0.0, ws.M(i, i)));
      max_fi = std::max(max_fi, fi);
      max_ratio = std::max(max_ratio, (1 + std::abs(prob.c(i))) / (1 + fi));
    }
    for (int j = 0; j < nb; ++j) {
      const auto& b = ws.blocks[j];
      for (int s = 0; s < b.Hll.rows(); ++s) {
        const double fi = std::sqrt(std::max(0.0, b.Hll(s, s)));
        max_fi = std::max(max_fi, fi);
        max_ratio = std::max(max_ratio, (1 + std::abs(prob.blocks[j]->local_cost()(s))) / (1 + fi));
      }
    }
  }
  const double z_scale = 10.0 * std::max(1.0, total_n * max_ratio);
  const double s_scale = 10.0 * std::max(1.0, (1 + std::max(max_fi, norm_f0)) / std::sqrt(total_n));

  // ---- starting point ---------------------------------------------------------------------
  const bool warm_x = warm && warm->x.size() == m;
  map.forward(ws.x, true, ws.u, threads);
  for_groups([&](int g) {
    for (int j : prob.group_blocks[g]) {
      auto& b = ws.blocks[j];
      const int n = prob.blocks[j]->size();
      if (warm_x) {
        prob.blocks[j]->value(ws.u[g], b.l, b.S);
        hermitian_part(b.S);
        Eigen::SelfAdjointEigenSolver<Mat<Scalar>> eig(b.S, Eigen::EigenvaluesOnly);
        const double lmin = eig.eigenvalues().minCoeff();
        const double floor = 1e-3 * (1 + eig.eigenvalues().cwiseAbs().maxCoeff());
        if (lmin < floor) b.S += Mat<Scalar>::Identity(n, n) * (floor - lmin);
        if (warm && j < static_cast<int>(warm->Z.size()) && warm->Z[j].rows() == n) {
          if constexpr (std::is_same_v<Scalar, double>) {
            b.Z = warm->Z[j].real();
          } else {
            b.Z = warm->Z[j];
          }
          Eigen::SelfAdjointEigenSolver<Mat<Scalar>> ez(b.Z, Eigen::EigenvaluesOnly);
          const double zmin = ez.eigenvalues().minCoeff();
          const double zfloor = 1e-3 * (1 + ez.eigenvalues().cwiseAbs().maxCoeff());
          if (zmin < zfloor) b.Z += Mat<Scalar>::Identity(n, n) * (zfloor - zmin);
        } else {
          b.Z = b.S.inverse() * (s_scale * z_scale * 1e-4);
        }
      } else {
        b.S = Mat<Scalar>::Identity(n, n) * s_scale;
        b.Z = Mat<Scalar>::Identity(n, n) * z_scale;
      }
    }
  });

  Result res;
  res.status = Status::IterationLimit;
  ws.rd.resize(m);
  int it = 0;
  int bad_steps = 0;
  double ap = 0, ad = 0;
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
    map.forward(ws.x, true, ws.u, threads);
    std::vector<char> chol_ok(nb, 1);
    for_groups([&](int g) {
      ws.gu[g].setZero();
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        const Block<Scalar>& blk = *prob.blocks[j];
        blk.value(ws.u[g], b.l, b.Rp);
        b.Rp -= b.S;
        hermitian_part(b.Rp);
        Eigen::LLT<Mat<Scalar>> ls(b.S), lz(b.Z);
        if (ls.info() != Eigen::Success || lz.info() != Eigen::Success) {
          chol_ok[j] = 0;
          continue;
        }
        b.LS = ls.matrixL();
        b.LZ = lz.matrixL();
        b.Sinv = ls.solve(Mat<Scalar>::Identity(blk.size(), blk.size()));
        hermitian_part(b.Sinv);
        blk.adjoint(b.Z, ws.gu[g], b.gl);
        b.rdl = blk.local_cost() - b.gl;
      }
    });
    if (cancelled) {
      res.status = Status::Cancelled;
      break;
    }
    if (std::find(chol_ok.begin(), chol_ok.end(), 0) != chol_ok.end()) {
      res.status = Status::NumericalTrouble;
      res.message = "iterate left the cone (Cholesky of S or Z failed)";
      break;
    }
    map.adjoint(ws.gu, ws.grad, threads);  // 𝒜*(Z), shared part
    ws.rd = prob.c - ws.grad;
    double pobj = prob.c.dot(ws.x) + prob.offset, dobj_raw = 0, rp_sq = 0, rd_sq = ws.rd.squaredNorm(), sz = 0;
    double az_sq = ws.grad.squaredNorm();
    for (int j = 0; j < nb; ++j) {
      const auto& b = ws.blocks[j];
      pobj += prob.blocks[j]->local_cost().dot(b.l);
      dobj_raw -= real_trace_product(b.F0, b.Z);
      rp_sq += b.Rp.squaredNorm();
      rd_sq += b.rdl.squaredNorm();
      az_sq += b.gl.squaredNorm();
      sz += real_trace_product(b.S, b.Z);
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
    if (gap <= opt.gap_tolerance && pres <= opt.feasibility_tolerance && dres <= opt.feasibility_tolerance) {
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

    // ---- Newton matrix ----------------------------------------------------------------------
    const auto tn = Clock::now();
    std::vector<char> hll_ok(nb, 1);
    for_groups([&](int g) {
      ws.Hg[g].setZero();
      for (int j : prob.group_blocks[g]) {
        auto& b = ws.blocks[j];
        prob.blocks[j]->schur(b.Sinv, b.Z, ws.Hg[g], b.Hul, b.Hll);
        if (b.Hll.rows() > 0) {
          b.Hll_llt.compute(b.Hll);
          if (b.Hll_llt.info() != Eigen::Success) {
            hll_ok[j] = 0;
            continue;
          }
          b.HllInvHlu = b.Hll_llt.solve(b.Hul.transpose());
          ws.Hg[g].noalias() -= b.Hul * b.HllInvHlu;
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
    map.hessian(ws.Hg, ws.M, threads);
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
      for_groups([&](int g) {
        ws.rg[g].setZero();
        for (int j : prob.group_blocks[g]) {
          auto& b = ws.blocks[j];
          const Block<Scalar>& blk = *prob.blocks[j];
          // W = T - S^-1 Rp Z with T = target S^-1 - Z [- S^-1 dSa dZa]
          b.W = b.Sinv * target - b.Z;
          b.tmp.noalias() = b.Sinv * b.Rp;
          b.W.noalias() -= b.tmp * b.Z;
          if (!predictor) {
            b.tmp.noalias() = b.Sinv * b.dSa;
            b.W.noalias() -= b.tmp * b.dZa;
          }
          blk.adjoint(b.W, ws.rg[g], b.gl);
          b.rl = b.gl - b.rdl;
          if (b.rl.size() > 0) {
            b.yl = b.Hll_llt.solve(b.rl);
            ws.rg[g].noalias() -= b.Hul * b.yl;
          }
        }
      });
      map.adjoint(ws.rg, ws.rhs, threads);
      ws.rhs -= ws.rd;
      ws.dx = m > 0 ? Eigen::VectorXd(ws.M_llt.solve(ws.rhs)) : Eigen::VectorXd();
      map.forward(ws.dx, false, ws.du, threads);
      for_groups([&](int g) {
        for (int j : prob.group_blocks[g]) {
          auto& b = ws.blocks[j];
          const Block<Scalar>& blk = *prob.blocks[j];
          if (b.rl.size() > 0) {
            b.dl = b.yl - b.HllInvHlu * ws.du[g];
          } else {
            b.dl.resize(0);
          }
          blk.apply(ws.du[g], b.dl, b.dS);
          b.dS += b.Rp;
          // dZ = T - herm(S^-1 dS Z), T as above
          b.dZ = b.Sinv * target - b.Z;
          if (!predictor) {
            b.tmp.noalias() = b.Sinv * b.dSa;
            b.dZ.noalias() -= b.tmp * b.dZa;
          }
          b.tmp.noalias() = b.Sinv * b.dS;
          b.dZ.noalias() -= b.tmp * b.Z;
          hermitian_part(b.dZ);
        }
      });
    };
    auto step_lengths = [&](double& alpha_p, double& alpha_d) {
      std::vector<double> sp(nb), sd(nb);
      for_groups([&](int g) {
        for (int j : prob.group_blocks[g]) {
          auto& b = ws.blocks[j];
          sp[j] = max_step<Scalar>(b.LS, b.dS, b.tmp);
          sd[j] = max_step<Scalar>(b.LZ, b.dZ, b.tmp);
        }
      });
      alpha_p = alpha_d = std::numeric_limits<double>::infinity();
      for (int j = 0; j < nb; ++j) {
        alpha_p = std::min(alpha_p, sp[j]);
        alpha_d = std::min(alpha_d, sd[j]);
      }
    };

    direction(true, 0.0);
    double app, adp;
    step_lengths(app, adp);
    app = std::min(1.0, app);
    adp = std::min(1.0, adp);
    double sz_aff = 0;
    for (int j = 0; j < nb; ++j) {
      auto& b = ws.blocks[j];
      b.dSa = b.dS;
      b.dZa = b.dZ;
      const Mat<Scalar> sa = b.S + app * b.dS;
      const Mat<Scalar> za = b.Z + adp * b.dZ;
      sz_aff += real_trace_product(sa, za);
    }
    const double mu_aff = std::max(0.0, sz_aff / total_n);
    double sigma = std::pow(std::min(1.0, mu_aff / mu), 3);
    sigma = std::clamp(sigma, 0.0, 1.0);
    direction(false, sigma * mu);
    step_lengths(ap, ad);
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
    for (int j = 0; j < nb; ++j) {
      auto& b = ws.blocks[j];
      if (b.l.size() > 0) b.l += ap * b.dl;
      b.S += ap * b.dS;
      b.Z += ad * b.dZ;
    }
  }
  res.iterations = it;
  res.x = ws.x;
  res.local.resize(nb);
  res.Z.resize(nb);
  for (int j = 0; j < nb; ++j) {
    res.local[j] = ws.blocks[j].l;
    res.Z[j] = ws.blocks[j].Z.template cast<std::complex<double>>();
  }
  res.wall_time_s = elapsed();
  res.newton_time_s = newton_time;
  return res;
}

template Result run_ipm<double>(const CoreProblem<double>&, const Options&, const WarmStart*, Workspace<double>&);
template Result run_ipm<std::complex<double>>(const CoreProblem<std::complex<double>>&, const Options&,
                                               const WarmStart*, Workspace<std::complex<double>>&);

}  // namespace detail
}  // namespace fdtune::sdp
