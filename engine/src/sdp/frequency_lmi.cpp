// Structured mode: the frequency-sampled LMI problem's blocks, validation, build and solve.
#include "fdtune/engine/sdp/frequency_lmi.h"

#include "fdtune/engine/types.h"
#include "frequency_problem.h"
#include "ipm_core.h"
#include "isa.h"

#include <Eigen/Eigenvalues>
#include <Eigen/QR>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <string>
#include <vector>

namespace fdtune::sdp {
namespace detail {
namespace {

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

}  // namespace

void build(const FrequencyLmiProblem& p, Built& B, bool batched, int threads, LaneBuffer* kernel_data) {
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

}  // namespace detail

namespace {

using detail::Built;
using detail::build;
using detail::FrequencyMap;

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

Result detail::solve_structured(const FrequencyLmiProblem& p, const Options& options, const WarmStart* warm) {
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
    const Result rg = solve_structured(g, options, nullptr);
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

}  // namespace fdtune::sdp
