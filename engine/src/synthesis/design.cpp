// Data-driven LPV 2DoF synthesis from FRFs (design.h).
#include "fdtune/engine/synthesis/design.h"

#include "parametrization.h"
#include "../parallel.h"

#include "fdtune/engine/codecs.h"
#include "fdtune/engine/reduction.h"
#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/sdpa_format.h"
#include "fdtune/engine/synthesis/pid_tune.h"
#include "fdtune/engine/types.h"
#include "fdtune/engine/weights.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <optional>
#include <set>
#include <sstream>
#include <utility>

namespace fdtune::synthesis {
namespace {
using detail::Parametrization;
constexpr double kPi = 3.14159265358979323846;
// The feedback steps' solver snapshot (sdp::Options::snapshot_gap), the start of the next step.
// Paper-size design, steps 2-5 together (session 10): 73 iterations from the 1e-1 snapshot, 89 from
// 3e-2, 102 from 3e-1, 86 from the last controller's parameters alone (without the solver's
// centrality correction: 89 from 1e-1, 108 from 1e-2 and from the parameters alone).
constexpr double kSnapshotGap = 1e-1;
using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

MatrixXd identity(Eigen::Index n) { return MatrixXd::Identity(n, n); }

/// Trapezoid weights of (Ts/π) ∫_0^{π/Ts} · dω on a grid (two-sided discrete H2 norm squared).
VectorXd h2_weights(const VectorXd& om, double ts) {
  const Eigen::Index n = om.size();
  VectorXd w = VectorXd::Zero(n);
  for (Eigen::Index k = 0; k + 1 < n; ++k) {
    const double h = 0.5 * (om(k + 1) - om(k));
    w(k) += h;
    w(k + 1) += h;
  }
  return w * (ts / kPi);
}

/// The design's per-sample matrices (plant, factors U = [X; Y], channel blocks) stay on the stack
/// up to this size (a 3×3 plant's U is 6 × 3): the same code with heap matrices above it.
constexpr int kSmall = 8;
using SmallMat = Eigen::Matrix<cd, Eigen::Dynamic, Eigen::Dynamic, 0, kSmall, kSmall>;

/// Largest singular value, as the square root of the largest eigenvalue of the smaller Gram
/// matrix (of m scaled by its largest real or imaginary part, no hypot per entry): ~3.3× faster
/// than a JacobiSVD for 3 × 3, and within a few units of the last digit of it (the largest
/// eigenvalue's error is eps relative to itself).
template <class M>
double sigma_max(const M& m) {
  if (m.size() == 0) return 0;
  const double s = std::max(m.real().cwiseAbs().maxCoeff(), m.imag().cwiseAbs().maxCoeff());
  if (!(s > 0) || !std::isfinite(s)) return s;
  const M a = m / s;
  const M g = a.rows() < a.cols() ? M(a * a.adjoint()) : M(a.adjoint() * a);
  const double l = Eigen::SelfAdjointEigenSolver<M>(g, Eigen::EigenvaluesOnly).eigenvalues().maxCoeff();
  return s * std::sqrt(std::max(l, 0.0));
}

/// Everything known about one design sample: plant, weights, the feedback reference Φc.
struct Sample {
  cd z;
  MatrixXcd P;           ///< ny × nu
  std::vector<cd> W;     ///< weight values per objective
};

struct PointData {
  std::string name;
  double value = 0, sigma = 0;
  std::vector<Sample> samples;
};

/// Augmented-plant blocks (G11, G12) of a channel at a sample (G21 = I).
/// Feedback (G22 = −P): T_yd [W I, −W P], T_yv [0, W P], T_ud [0, W I].
/// Feedforward (G22 = 0, S = Y Φ⁻¹ of the final feedback, d = z^{−N_a}):
///   T_eyd [W d S, −W S P], T_yyd [W d (I − S), W S P].
template <class M, class MS>
void channel_blocks(const std::string& ch, cd W, const M& P, const MS* S, cd delay, M& G11, M& G12) {
  const Eigen::Index ny = P.rows(), nu = P.cols();
  if (ch == "T_yd") {
    G11 = W * M::Identity(ny, ny);
    G12 = -W * P;
  } else if (ch == "T_yv") {
    G11 = M::Zero(ny, ny);
    G12 = W * P;
  } else if (ch == "T_ud") {
    G11 = M::Zero(nu, ny);
    G12 = W * M::Identity(nu, nu);
  } else if (ch == "T_eyd") {
    G11 = W * delay * *S;
    G12.noalias() = -W * (*S) * P;
  } else {  // T_yyd
    G11 = W * delay * (M::Identity(ny, ny) - *S);
    G12.noalias() = W * (*S) * P;
  }
}

/// The closed-loop channel value T = G11 + G12 X Φ⁻¹ with Φ = Y − G22 X (Φ given).
template <class M>
M channel_value(const M& G11, const M& G12, const M& X, const M& Phi) {
  M N;
  N.noalias() = G11 * Phi;
  N.noalias() += G12 * X;
  const M PhiT = Phi.transpose(), NT = N.transpose();
  return Eigen::PartialPivLU<M>(PhiT).solve(NT).transpose();  // N Φ⁻¹
}

/// The parametrisation's coordinates a_kb = lift_b(σ_p) β_b(z_k) at every point p, sample k and
/// column b (U_k[:, b] = Θ_b a_kb), computed once per stage: every design step evaluates the
/// factors at every sample twice (build_problem, evaluate); Parametrization::factors would solve
/// for β and form the lift each time. The same operations, so the same values.
struct Coordinates {
  std::vector<std::vector<std::vector<VectorXcd>>> a;  ///< [point][sample][column]
  MatrixXcd factors(const Parametrization& par, const VectorXd& x, size_t p, size_t k) const { return par.factors(x, a[p][k]); }
  template <class M>
  void factors_into(const Parametrization& par, const VectorXd& x, size_t p, size_t k, M& U) const {
    par.factors_into(x, a[p][k], U);
  }
};

Coordinates coordinates_of(const Parametrization& par, const std::vector<PointData>& pts, int threads) {
  Coordinates c;
  c.a.resize(pts.size());
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), threads, [&](int pi, int) {
    const size_t p = static_cast<size_t>(pi);
    for (const Sample& s : pts[p].samples) {
      std::vector<VectorXcd> cols;
      for (int b = 0; b < par.nin; ++b) cols.push_back(par.coordinates(b, s.z, pts[p].sigma));
      c.a[p].push_back(std::move(cols));
    }
  });
  return c;
}

struct StageData {
  const Coordinates* coords = nullptr;  ///< of the stage's parametrisation at its points' samples
  bool feedforward = false;
  const std::vector<Objective>* objectives = nullptr;
  int preview = 0;
  const std::vector<std::vector<MatrixXcd>>* S = nullptr;  ///< feedforward: S per point and sample
};

struct Evaluation {
  double objective = 0;   ///< mean over points of Σ_H2 Σ_k w_k ‖W T‖_F²
  double hinf_worst = 0;  ///< max over H∞ objectives, points, samples of σ̄(W T)
};

/// The objective and worst H∞ value of one point's samples (M: the per-sample matrix type).
template <class M>
void evaluate_point(const Parametrization& par, const VectorXd& x, const PointData& pt, size_t p, const StageData& st,
                    const VectorXd& quad, double& jp, double& hinf) {
  const int nout = par.nout;
  M U, X, Y, Phi, P, S, G11, G12;
  for (size_t k = 0; k < pt.samples.size(); ++k) {
    const Sample& s = pt.samples[k];
    st.coords->factors_into(par, x, p, k, U);
    X = U.topRows(nout);
    Y = U.bottomRows(par.nin);
    P = s.P;
    Phi = Y;
    if (st.feedforward) S = (*st.S)[p][k];
    else Phi.noalias() += P * X;
    const cd delay = std::pow(s.z, -st.preview);
    for (size_t o = 0; o < st.objectives->size(); ++o) {
      const Objective& ob = (*st.objectives)[o];
      channel_blocks(ob.channel, s.W[o], P, st.feedforward ? &S : nullptr, delay, G11, G12);
      const M T = channel_value(G11, G12, X, Phi);
      if (ob.norm == Norm::H2) jp += quad(static_cast<Eigen::Index>(k)) * T.squaredNorm();
      else hinf = std::max(hinf, sigma_max(T));
    }
  }
}

Evaluation evaluate(const Parametrization& par, const VectorXd& x, const std::vector<PointData>& pts, const StageData& st,
                    const VectorXd& quad, int threads) {
  // Per point in parallel, summed in point order (the same value for any thread count).
  std::vector<double> jps(pts.size(), 0.0), worst(pts.size(), 0.0);
  const bool small = par.rows() <= kSmall;
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), threads, [&](int pi, int) {
    const size_t p = static_cast<size_t>(pi);
    double jp = 0, hinf = 0;
    if (small) evaluate_point<SmallMat>(par, x, pts[p], p, st, quad, jp, hinf);
    else evaluate_point<MatrixXcd>(par, x, pts[p], p, st, quad, jp, hinf);
    jps[p] = jp;
    worst[p] = hinf;
  });
  Evaluation ev;
  for (size_t p = 0; p < pts.size(); ++p) {
    ev.objective += jps[p] / static_cast<double>(pts.size());
    ev.hinf_worst = std::max(ev.hinf_worst, worst[p]);
  }
  return ev;
}

/// One point's LMI blocks of the convex step around Φc = Φ(x_c) (M: the per-sample matrix type).
template <class M>
void build_point(const Parametrization& par, const VectorXd& xc, const PointData& pt, size_t p, const StageData& st,
                 const VectorXd& quad, double h2_scale, double hinf_margin, double np,
                 std::vector<std::vector<sdp::LmiBlock>>& samples) {
  const int nout = par.nout, nin = par.nin;
  M U, P, S, G22, Phic, G11, G12;
  MatrixXcd G11d, G12d, G22d, Phicd;  // make_lmi_block's arguments (their storage reused)
  for (size_t k = 0; k < pt.samples.size(); ++k) {
    const Sample& s = pt.samples[k];
    st.coords->factors_into(par, xc, p, k, U);
    P = s.P;
    if (st.feedforward) {
      G22 = M::Zero(nin, nout);
      S = (*st.S)[p][k];
    } else {
      G22 = -P;
    }
    Phic = U.bottomRows(nin);
    Phic.noalias() -= G22 * U.topRows(nout);
    const cd delay = std::pow(s.z, -st.preview);
    // Every block is congruence-scaled (sdp::scale_lmi_block): Φc → 0 towards z = 1 with integral
    // action and the quadrature weights span decades; unscaled, the iterations stall at a dual
    // residual near 1e-5.
    const double phic_norm = sigma_max(Phic);
    G22d = G22;
    Phicd = Phic;
    std::vector<sdp::LmiBlock> blocks;
    for (size_t o = 0; o < st.objectives->size(); ++o) {
      const Objective& ob = (*st.objectives)[o];
      channel_blocks(ob.channel, s.W[o], P, st.feedforward ? &S : nullptr, delay, G11, G12);
      const bool h2 = ob.norm == Norm::H2;
      if (!h2) {  // design margin against inter-sample peaks: σ̄(W T) ≤ 1/(1 + margin) on the samples
        G11 *= 1.0 + hinf_margin;
        G12 *= 1.0 + hinf_margin;
      }
      G11d = G11;
      G12d = G12;
      const double w = h2 ? quad(static_cast<Eigen::Index>(k)) * h2_scale / np : 0.0;
      sdp::LmiBlock blk = sdp::make_lmi_block(h2 ? sdp::LmiKind::H2 : sdp::LmiKind::Hinf, G11d, G12d, G22d, Phicd, w);
      sdp::scale_lmi_block(blk, phic_norm);
      blocks.push_back(std::move(blk));
    }
    samples.push_back(std::move(blocks));
  }
}

/// The convex step around Φc = Φ(x_c) (eq. 25/30), H2 weights scaled by `h2_scale`.
sdp::FrequencyLmiProblem build_problem(const Parametrization& par, const VectorXd& xc, const std::vector<PointData>& pts,
                                       const StageData& st, const VectorXd& quad, double h2_scale, bool integral, double hinf_margin,
                                       int threads) {
  std::vector<cd> z;
  std::vector<double> sig;
  for (const Sample& s : pts.front().samples) z.push_back(s.z);
  for (const PointData& pd : pts) sig.push_back(pd.sigma);
  sdp::FrequencyLmiProblem prob = par.skeleton(z, sig);
  const double np = static_cast<double>(pts.size());
  const bool small = par.rows() <= kSmall;
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), threads, [&](int pi, int) {  // each point its own samples
    const size_t p = static_cast<size_t>(pi);
    if (small) build_point<SmallMat>(par, xc, pts[p], p, st, quad, h2_scale, hinf_margin, np, prob.points[p].samples);
    else build_point<MatrixXcd>(par, xc, pts[p], p, st, quad, h2_scale, hinf_margin, np, prob.points[p].samples);
  });
  par.equalities(integral, prob.A_eq, prob.b_eq);
  return prob;
}

/// Whether a convex step's result can be used as the next controller: Optimal, or an interior-point
/// run that stalled (numerical_trouble / iteration_limit) with a relative gap ≤ 1e-3 at a point
/// whose LMIs hold (scaled λ_min ≥ −1e-9 in every block, checked here, not taken from the solver).
/// A stall comes from the dual step collapsing near the optimum (before the solver's start rule
/// was scaled per block, every step at 15×500 samples stopped at gap ~1e-4; now they reach the
/// tolerance, but a run can still stall); the primal point is what the design uses — it is
/// feasible, at most the gap above the step's optimum, and its true objective is re-evaluated and
/// must not rise — so a stall costs convergence speed, not correctness.
bool step_usable(const sdp::FrequencyLmiProblem& prob, const sdp::Result& r, StepRecord& rec) {
  if (r.status == sdp::Status::Optimal) return true;
  if (r.status != sdp::Status::NumericalTrouble && r.status != sdp::Status::IterationLimit) return false;
  if (r.x.size() != sdp::num_params(prob) || !r.x.allFinite() || !(r.gap <= 1e-3)) return false;
  const std::vector<double> eig = sdp::scaled_min_eigenvalues(prob, r);
  const double worst = eig.empty() ? 0.0 : *std::min_element(eig.begin(), eig.end());
  if (!(worst >= -1e-9)) return false;
  rec.near_optimal = true;
  return true;
}

/// Least-squares fit of target factors U_c (per point, per sample) into the parametrisation,
/// relative weighting per sample, subject to the equalities (KKT system).
VectorXd fit_factors(const Parametrization& par, const std::vector<PointData>& pts, const std::vector<std::vector<MatrixXcd>>& Uc,
                     const MatrixXd& A_eq, const VectorXd& b_eq, int threads) {
  const int np = par.num_params;
  // Normal equations per point in parallel, summed in point order (thread-count independent).
  std::vector<MatrixXd> Hp(pts.size());
  std::vector<VectorXd> gp(pts.size());
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), threads, [&](int pi, int) {
    const size_t p = static_cast<size_t>(pi);
    MatrixXd& H = Hp[p];
    VectorXd& g = gp[p];
    H = MatrixXd::Zero(np, np);
    g = VectorXd::Zero(np);
    for (size_t k = 0; k < pts[p].samples.size(); ++k) {
      const MatrixXcd& U = Uc[p][k];
      const double wk = 1.0 / std::max(U.squaredNorm(), 1e-300);
      for (int b = 0; b < par.nin; ++b) {
        const VectorXcd a = par.coordinates(b, pts[p].samples[k].z, pts[p].sigma);
        const MatrixXd Maa = (a.conjugate() * a.transpose()).real() * wk;  // (c, c') = Re(conj(a_c) a_c')
        for (int i = 0; i < par.rows(); ++i) {
          for (int c = 0; c < par.d(b); ++c) {
            g(par.index(b, i, c)) += wk * (a(c) * std::conj(U(i, b))).real();
            for (int c2 = 0; c2 < par.d(b); ++c2) H(par.index(b, i, c), par.index(b, i, c2)) += Maa(c, c2);
          }
        }
      }
    }
  });
  MatrixXd H = MatrixXd::Zero(np, np);
  VectorXd g = VectorXd::Zero(np);
  for (size_t p = 0; p < pts.size(); ++p) {
    H += Hp[p];
    g += gp[p];
  }
  H += 1e-12 * std::max(1.0, H.diagonal().maxCoeff()) * identity(np);
  const Eigen::Index ne = A_eq.rows();
  MatrixXd K = MatrixXd::Zero(np + ne, np + ne);
  K.topLeftCorner(np, np) = H;
  K.topRightCorner(np, ne) = A_eq.transpose();
  K.bottomLeftCorner(ne, np) = A_eq;
  VectorXd rhs(np + ne);
  rhs << g, b_eq;
  const VectorXd sol = K.fullPivLu().solve(rhs);
  return sol.head(np);
}

/// Scalar m_b(z) = Π_j (z − λ_j) z^{n−m} / Π_i (z − α_i) for the poles λ of column b of K_c
/// (all poles if m ≤ n, else only those with |λ| ≥ 1 − 1e-9): Y_c = diag(m_b), X_c = K_c diag(m_b)
/// lie in the parametrisation exactly when m ≤ n.
std::vector<VectorXcd> column_poles(const StateSpace& Kc, const Parametrization& par) {
  std::vector<VectorXcd> out;
  for (int b = 0; b < par.nin; ++b) {
    StateSpace col(Kc.A, Kc.B.col(b), Kc.C, Kc.D.col(b), Kc.sample_time);
    const StateSpace m = col.states() > 0 ? minimal_realization(col) : col;
    VectorXcd poles = m.states() > 0 ? m.poles() : VectorXcd();
    if (poles.size() > par.chain(b)) {
      std::vector<cd> keep;
      for (Eigen::Index i = 0; i < poles.size(); ++i)
        if (std::abs(poles(i)) >= 1 - 1e-9) keep.push_back(poles(i));
      if (static_cast<int>(keep.size()) > par.chain(b)) keep.resize(par.chain(b));
      poles = Eigen::Map<VectorXcd>(keep.data(), static_cast<Eigen::Index>(keep.size()));
    }
    out.push_back(poles);
  }
  return out;
}

cd m_value(const VectorXcd& poles, const MatrixXd& A, cd z) {
  cd v = 1.0;
  const Eigen::Index n = A.rows();
  for (Eigen::Index i = 0; i < n; ++i) {
    const cd num = i < poles.size() ? z - poles(i) : z;
    v *= num / (z - A(i, i));
  }
  return v;
}

std::vector<MatrixXcd> evaluate_on(const StateSpace& sys, const std::vector<cd>& zs) {
  std::vector<MatrixXcd> out;
  FrequencyEvaluator ev(sys);
  MatrixXcd m;
  for (cd z : zs) {
    ev.evaluate(z, m);
    out.push_back(m);
  }
  return out;
}

MatrixXd singular_value_rows(const std::vector<MatrixXcd>& T) {
  if (T.empty()) return MatrixXd();
  const Eigen::Index m = std::min(T.front().rows(), T.front().cols());
  MatrixXd sv(static_cast<Eigen::Index>(T.size()), m);
  for (size_t k = 0; k < T.size(); ++k) sv.row(static_cast<Eigen::Index>(k)) = Eigen::JacobiSVD<MatrixXcd>(T[k]).singularValues().transpose();
  return sv;
}

/// Closed-loop channel values on a grid from K, F state-space responses.
struct LoopValues {
  std::vector<MatrixXcd> S, K, F;
};

std::vector<MatrixXcd> channel_on_grid(const std::string& ch, const std::vector<MatrixXcd>& P, const LoopValues& lv,
                                       const std::vector<cd>& zs, int preview) {
  std::vector<MatrixXcd> out;
  for (size_t k = 0; k < P.size(); ++k) {
    const MatrixXcd& S = lv.S[k];
    const MatrixXcd I = MatrixXcd::Identity(S.rows(), S.cols());
    const cd d = std::pow(zs[k], -preview);
    if (ch == "T_yd") out.push_back(S);
    else if (ch == "T_yv") out.push_back(I - S);
    else if (ch == "T_ud") out.push_back(lv.K[k] * S);
    else if (ch == "T_eyd") out.push_back(S * (d * I - P[k] * lv.F[k]));
    else out.push_back(S * P[k] * (lv.K[k] * d + lv.F[k]));
  }
  return out;
}

double channel_h2(const std::vector<MatrixXcd>& T, const VectorXcd& W, const VectorXd& quad) {
  double j = 0;
  for (size_t k = 0; k < T.size(); ++k) j += quad(static_cast<Eigen::Index>(k)) * std::norm(W(static_cast<Eigen::Index>(k))) * T[k].squaredNorm();
  return j;
}

/// The solver's part of a history record (objective in the stage's units: the raw optimum / scale).
StepRecord solver_record(const std::string& stage, int step, const sdp::Result& r, double scale) {
  StepRecord rec;
  rec.stage = stage;
  rec.step = step;
  rec.solver_status = r.status;
  rec.solver_iterations = r.iterations;
  rec.solver_gap = r.gap;
  rec.min_gamma = r.min_gamma;
  rec.convex_bound = r.objective / scale;
  return rec;
}

nlohmann::json number_or_null(double v) {
  if (std::isnan(v)) return nullptr;
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  return v;
}

MatrixXd matrix_from_json(const nlohmann::json& j, const std::string& field) {
  if (!j.is_array()) throw_invalid(field, "expected an array of rows");
  const Eigen::Index r = static_cast<Eigen::Index>(j.size());
  const Eigen::Index c = r == 0 ? 0 : static_cast<Eigen::Index>(j[0].size());
  MatrixXd m(r, c);
  for (Eigen::Index i = 0; i < r; ++i) {
    if (!j[i].is_array() || static_cast<Eigen::Index>(j[i].size()) != c)
      throw_invalid(field + "[" + std::to_string(i) + "]", "expected " + std::to_string(c) + " entries");
    for (Eigen::Index k = 0; k < c; ++k) {
      if (!j[i][k].is_number()) throw_invalid(field + "[" + std::to_string(i) + "][" + std::to_string(k) + "]", "expected a number");
      m(i, k) = j[i][k].get<double>();
    }
  }
  return m;
}
}  // namespace

// ---------------------------------------------------------------------------------------------

std::string to_string(DesignStatus s) {
  switch (s) {
    case DesignStatus::Converged: return "converged";
    case DesignStatus::IterationLimit: return "iteration_limit";
    case DesignStatus::Infeasible: return "infeasible";
    case DesignStatus::Cancelled: return "cancelled";
    case DesignStatus::SolverFailure: return "solver_failure";
  }
  return "unknown";
}

StateSpace LpvFactors::quotient(double sigma) const {
  MatrixXd CXs = CX.front(), CYs = CY.front();
  double s = 1;
  for (size_t i = 1; i < CX.size(); ++i) {
    s *= sigma;
    CXs += s * CX[i];
    CYs += s * CY[i];
  }
  const MatrixXd D2inv = D2.inverse();
  return StateSpace(A - B * D2inv * CYs, B * D2inv, CXs - D1 * D2inv * CYs, D1 * D2inv, sample_time);  // eq. 29
}

std::vector<int> design_grid_indices(const FrequencyResponseSet& frf, const GridSpec& grid) {
  const VectorXd om = frf.frequencies_rad_s();
  const int nf = static_cast<int>(om.size());
  if (!grid.log) {
    std::vector<int> all(nf);
    for (int k = 0; k < nf; ++k) all[k] = k;
    return all;
  }
  std::set<int> idx;
  const double lo = grid.min_rad_s > 0 ? grid.min_rad_s : om(0);
  const double hi = grid.max_rad_s > 0 ? grid.max_rad_s : om(nf - 1);
  for (int i = 0; i < grid.points; ++i) {
    const double w = lo * std::pow(hi / lo, grid.points == 1 ? 0.0 : double(i) / (grid.points - 1));
    int best = 0;
    for (int k = 1; k < nf; ++k)
      if (std::abs(std::log(om(k) / w)) < std::abs(std::log(om(best) / w))) best = k;
    if (om(best) >= lo * (1 - 1e-12) && om(best) <= hi * (1 + 1e-12)) idx.insert(best);
  }
  if (grid.peak_points > 0) {
    // Resonance peaks of g = σ̄(P_p) of every operating point (a peak of one point can hide under
    // the response of another): local maxima at least √2 above the minimum of g within a factor
    // 1.25 in frequency on one side (prominence, independent of the sampling density); each keeps
    // the measured samples within ±peak_points of it.
    const int h = grid.peak_points;
    for (const auto& op : frf.operating_points) {
      VectorXd g(nf);
      for (int k = 0; k < nf; ++k) g(k) = sigma_max(op.response[k]);
      for (int k = 1; k + 1 < nf; ++k) {
        if (!(g(k) > g(k - 1) && g(k) >= g(k + 1))) continue;
        double lmin = g(k), rmin = g(k);
        for (int i = k - 1; i >= 0 && om(i) >= om(k) / 1.25; --i) lmin = std::min(lmin, g(i));
        for (int i = k + 1; i < nf && om(i) <= om(k) * 1.25; ++i) rmin = std::min(rmin, g(i));
        if (g(k) < std::sqrt(2.0) * std::min(lmin, rmin)) continue;
        const int a = std::max(0, k - h), b = std::min(nf - 1, k + h);
        for (int i = a; i <= b; ++i)
          if (om(i) >= lo * (1 - 1e-12) && om(i) <= hi * (1 + 1e-12)) idx.insert(i);
      }
    }
  }
  if (idx.size() < 2) throw_invalid("grid", "selects fewer than 2 measured frequencies in [" + format_number(lo) + ", " + format_number(hi) + "] rad/s");
  return {idx.begin(), idx.end()};
}

DesignResult design(const FrequencyResponseSet& frf, const DesignSpec& spec, const DesignOptions& options) {
  const auto t_start = Clock::now();
  frf.validate();
  const double ts = frf.sample_time;
  if (!(ts > 0)) throw_invalid("frf.sample_time", "the design needs sampled data (> 0), got " + format_number(ts));
  const int ny = static_cast<int>(frf.ny()), nu = static_cast<int>(frf.nu());
  if (frf.operating_points.empty()) throw_invalid("frf.operating_points", "empty");
  auto report = [&](const std::string& stage, int step, int max_steps, const sdp::IterationInfo* info, double best) {
    if (options.progress) options.progress(DesignProgress{stage, step, max_steps, info, best});
  };
  auto cancelled = [&] { return options.cancel && options.cancel->load(); };

  DesignResult res;
  res.preview_horizon = spec.feedforward.enabled ? spec.feedforward.preview_horizon : 0;

  // Scheduling map.
  SchedulingMap map;
  const int degree = spec.scheduling.degree;
  std::vector<double> values;
  for (size_t p = 0; p < frf.operating_points.size(); ++p) {
    const auto& op = frf.operating_points[p];
    if (degree > 0) {
      auto it = op.point.scheduling.find(spec.scheduling.variable);
      if (it == op.point.scheduling.end())
        throw_invalid("scheduling.variable", "\"" + spec.scheduling.variable + "\" is not a scheduling value of operating point \"" +
                                                 op.point.name + "\"");
      values.push_back(it->second);
    } else {
      values.push_back(0);
    }
  }
  if (degree > 0) {
    map.variable = spec.scheduling.variable;
    const double lo = spec.scheduling.has_range ? spec.scheduling.min : *std::min_element(values.begin(), values.end());
    const double hi = spec.scheduling.has_range ? spec.scheduling.max : *std::max_element(values.begin(), values.end());
    map.center = 0.5 * (lo + hi);
    map.half_range = hi > lo ? 0.5 * (hi - lo) : 1.0;
  }

  // Grids.
  const VectorXd om_all = frf.frequencies_rad_s();
  const std::vector<int> didx = design_grid_indices(frf, spec.grid);
  res.check_frequencies = om_all;
  res.design_frequencies.resize(static_cast<Eigen::Index>(didx.size()));
  for (size_t k = 0; k < didx.size(); ++k) res.design_frequencies(static_cast<Eigen::Index>(k)) = om_all(didx[k]);
  const VectorXd& om = res.design_frequencies;
  const VectorXd quad = h2_weights(om, ts);
  std::vector<cd> zs;
  for (Eigen::Index k = 0; k < om.size(); ++k) zs.push_back(std::exp(cd(0, om(k) * ts)));

  auto weight_values = [&](const std::vector<Objective>& objs, const VectorXd& grid) {
    std::vector<VectorXcd> w;
    for (const Objective& o : objs) w.push_back(evaluate_weight(o.weight, grid));
    return w;
  };
  std::vector<PointData> pts(frf.operating_points.size());
  {
    const std::vector<VectorXcd> wfb = weight_values(spec.objectives, om);
    for (size_t p = 0; p < pts.size(); ++p) {
      pts[p].name = frf.operating_points[p].point.name;
      pts[p].value = values[p];
      pts[p].sigma = degree > 0 ? map.sigma(values[p]) : 0.0;
      for (size_t k = 0; k < didx.size(); ++k) {
        Sample s;
        s.z = zs[k];
        s.P = frf.operating_points[p].response[static_cast<size_t>(didx[k])];
        for (const VectorXcd& w : wfb) s.W.push_back(w(static_cast<Eigen::Index>(k)));
        pts[p].samples.push_back(std::move(s));
      }
    }
  }

  // Initial controller.
  const Parametrization par = Parametrization::build(nu, ny, degree, spec.controller, om, ts);
  MatrixXd A_eq;
  VectorXd b_eq;
  par.equalities(spec.integral_action, A_eq, b_eq);
  VectorXd x;
  if (options.warm && options.warm->feedback_params.size() == par.num_params) {
    x = options.warm->feedback_params;
    res.initial_controller = options.warm->points.empty() ? StateSpace() : options.warm->points.front().controller;
  } else {
    report("pid", 0, 0, nullptr, 0);
    StateSpace Kc;
    if (spec.initial.pid) {
      Kc = tune_pid(frf, spec.initial.bandwidth_rad_s, spec.initial.phase_margin_deg).controller;
    } else {
      Kc = spec.initial.state_space;
      if (Kc.inputs() != ny || Kc.outputs() != nu)
        throw_invalid("initial_controller", "is " + std::to_string(Kc.outputs()) + "x" + std::to_string(Kc.inputs()) + ", expected " +
                                                std::to_string(nu) + "x" + std::to_string(ny) + " (inputs x outputs of the plant)");
    }
    res.initial_controller = Kc;
    report("fit", 0, 0, nullptr, 0);
    const std::vector<VectorXcd> poles = column_poles(Kc, par);
    const std::vector<MatrixXcd> Kz = evaluate_on(Kc, zs);
    std::vector<std::vector<MatrixXcd>> Uc(pts.size());
    for (size_t p = 0; p < pts.size(); ++p)
      for (size_t k = 0; k < zs.size(); ++k) {
        MatrixXcd U(nu + ny, ny);
        U.bottomRows(ny).setZero();
        for (int b = 0; b < ny; ++b) {
          const cd m = m_value(poles[b], par.A[b], zs[k]);
          U.block(0, b, nu, 1) = Kz[k].col(b) * m;
          U(nu + b, b) = m;
        }
        Uc[p].push_back(U);
      }
    x = fit_factors(par, pts, Uc, A_eq, b_eq, spec.threads);
  }

  // Feedback iterations (Remark 4).
  const Coordinates fb_coords = coordinates_of(par, pts, spec.threads);
  StageData fb;
  fb.coords = &fb_coords;
  fb.objectives = &spec.objectives;
  const Evaluation ev0 = evaluate(par, x, pts, fb, quad, spec.threads);
  res.initial_objective = ev0.objective;
  const double h2_scale = ev0.objective > 0 && std::isfinite(ev0.objective) ? 1.0 / ev0.objective : 1.0;
  const int max_steps = options.max_iterations > 0 ? options.max_iterations : spec.max_iterations;
  sdp::Options sopt;
  sopt.max_iterations = spec.solver_max_iterations;
  sopt.threads = spec.threads;
  sopt.gap_tolerance = spec.solver_gap_tolerance;
  sopt.feasibility_tolerance = spec.solver_feasibility_tolerance;
  sopt.cancel = options.cancel;
  sdp::Workspace solver_storage;  // the steps' solves reuse their per-block storage
  sopt.workspace = &solver_storage;
  // Steps before a stage's last are linearised again: a looser gap and dual residual
  // (DesignSpec); their x stays primal feasible to solver_feasibility_tolerance.
  auto step_tolerances = [&](int step, int last) {
    const bool intermediate = step < last;
    sopt.gap_tolerance = intermediate ? std::max(spec.solver_gap_tolerance, spec.solver_intermediate_gap_tolerance) : spec.solver_gap_tolerance;
    sopt.dual_feasibility_tolerance =
        intermediate ? std::max(spec.solver_feasibility_tolerance, spec.solver_intermediate_gap_tolerance) : 0.0;
  };
  sopt.snapshot_gap = kSnapshotGap;
  double best = std::numeric_limits<double>::infinity();
  VectorXd best_x;
  sdp::Result best_r;
  const sdp::Result* resumed = options.warm && options.warm->feedback_solver.x.size() > 0 ? &options.warm->feedback_solver : nullptr;
  res.status = DesignStatus::IterationLimit;
  for (int step = 1; step <= max_steps; ++step) {
    if (cancelled()) {
      res.status = DesignStatus::Cancelled;
      break;
    }
    const auto t0 = Clock::now();
    const VectorXd& xc = best_x.size() ? best_x : x;
    const sdp::FrequencyLmiProblem prob = build_problem(par, xc, pts, fb, quad, h2_scale, spec.integral_action, spec.grid.hinf_margin, spec.threads);
    if (step == 1 && !options.export_sdpa.empty()) {  // atomically (sdp::write_sdpa_file is not)
      std::ostringstream text;
      sdp::write_sdpa(text, sdp::to_sdpa(prob).sdpa, "fdtune design: first feedback convex step");
      write_file_atomic(options.export_sdpa, text.str());
    }
    sopt.progress = [&](const sdp::IterationInfo& info) { report("feedback", step, max_steps, &info, best); };
    // The previous solver state (local variables, dual Z) is a warm start only for the problem it
    // came from up to a weight change (DesignOptions::warm, first step). After a step K_c has
    // moved, and that final state sits on the boundary of the old feasible set: from it, steps
    // 2-5 of the paper-size design took 28-41 iterations (session 6).
    sdp::WarmStart warm;
    warm.x = xc;
    if (step == 1 && resumed && resumed->x.size() == xc.size()) {
      warm.local = resumed->local;
      warm.Z = resumed->Z;
    }
    // Later steps start from the last accepted step's snapshot: its iterate when the relative
    // gap and residuals first fell below kSnapshotGap, well inside the feasible set (the
    // linearisation at its optimum keeps that iterate feasible with about the same slack). Its Z
    // is left out: it is scaled by the old step's congruence (scale_lmi_block) and, measured on
    // the paper-size design, the steps took more iterations with it than without.
    if (step > 1 && best_r.snapshot.x.size() == xc.size()) {
      warm.x = best_r.snapshot.x;
      warm.local = best_r.snapshot.local;
    }
    // (an exported first step is solved to the final tolerances, to be compared with other solvers)
    step_tolerances(step == 1 && !options.export_sdpa.empty() ? max_steps : step, max_steps);
    sdp::Result r = sdp::solve(prob, sopt, &warm);
    if (step == 1) res.first_step_solver_objective = r.objective;
    StepRecord rec = solver_record("feedback", step, r, h2_scale);
    if (step_usable(prob, r, rec)) {
      const Evaluation ev = evaluate(par, r.x, pts, fb, quad, spec.threads);
      rec.objective = ev.objective;
      rec.hinf_worst = ev.hinf_worst;
      rec.time_s = seconds_since(t0);
      const bool rose = ev.objective > best;
      if (!rose) {
        rec.accepted = true;
        const double prev = best;
        best = ev.objective;
        best_x = r.x;
        best_r = std::move(r);  // (its per-block Z and local vectors: ~30 000 small matrices, not copied)
        res.history.push_back(rec);
        if (std::isfinite(prev) && (prev - best) <= spec.relative_tolerance * std::abs(prev)) {
          res.status = DesignStatus::Converged;
          res.message = "relative decrease " + format_number((prev - best) / std::abs(prev)) + " below tolerance";
          break;
        }
      } else {
        res.history.push_back(rec);
        res.status = DesignStatus::Converged;
        res.message = "objective rose at step " + std::to_string(step) + " (" + format_number(ev.objective) + " > " + format_number(best) +
                      "); kept the best";
        break;
      }
    } else {
      rec.time_s = seconds_since(t0);
      res.history.push_back(rec);
      if (best_x.size() == 0) {
        res.status = r.status == sdp::Status::Infeasible ? DesignStatus::Infeasible
                     : r.status == sdp::Status::Cancelled ? DesignStatus::Cancelled
                                                          : DesignStatus::SolverFailure;
        res.min_gamma = r.min_gamma;
        res.message = "first feedback step: solver " + sdp::to_string(r.status) +
                      (std::isnan(r.min_gamma) ? std::string() : ", smallest gamma " + format_number(r.min_gamma) +
                                                                     " (the H-inf constraints hold with 1/gamma-scaled weights)") +
                      (r.message.empty() ? std::string() : ": " + r.message);
        res.total_time_s = seconds_since(t_start);
        return res;
      }
      res.status = r.status == sdp::Status::Cancelled ? DesignStatus::Cancelled : DesignStatus::Converged;
      res.message = "step " + std::to_string(step) + ": solver " + sdp::to_string(r.status) + "; kept the best";
      break;
    }
  }
  if (best_x.size() == 0) {  // cancelled before any step
    res.total_time_s = seconds_since(t_start);
    if (res.message.empty()) res.message = "cancelled before the first feedback step finished";
    return res;
  }
  res.objective = best;
  res.feedback_params = best_x;
  res.feedback_solver = std::move(best_r);
  res.feedback = par.to_factors(best_x, ts, map);

  // Feedforward (eq. 31-39, preview N_a).
  std::optional<Parametrization> ffpar;
  VectorXd fx;
  if (spec.feedforward.enabled && res.status != DesignStatus::Cancelled) {
    std::vector<std::vector<MatrixXcd>> S(pts.size());
    const std::vector<VectorXcd> wff = weight_values(spec.feedforward.objectives, om);
    std::vector<PointData> fpts = pts;
    fdtune::detail::parallel_for(static_cast<int>(pts.size()), spec.threads, [&](int pi, int) {  // each point its own slots
      const size_t p = static_cast<size_t>(pi);
      for (size_t k = 0; k < pts[p].samples.size(); ++k) {
        const MatrixXcd U = fb_coords.factors(par, best_x, p, k);
        const MatrixXcd Y = U.bottomRows(ny), Phi = Y + pts[p].samples[k].P * U.topRows(nu);
        S[p].push_back(Phi.transpose().partialPivLu().solve(Y.transpose()).transpose());  // Y Φ⁻¹
        fpts[p].samples[k].W.clear();
        for (const VectorXcd& w : wff) fpts[p].samples[k].W.push_back(w(static_cast<Eigen::Index>(k)));
      }
    });
    StageData ff;
    ff.feedforward = true;
    ff.objectives = &spec.feedforward.objectives;
    ff.preview = spec.feedforward.preview_horizon;
    ff.S = &S;
    ffpar = Parametrization::build(nu, ny, degree, spec.feedforward.parametrization, om, ts);
    ffpar->unit_static_gain = spec.feedforward.static_gain_identity;
    const Coordinates ff_coords = coordinates_of(*ffpar, fpts, spec.threads);
    ff.coords = &ff_coords;
    MatrixXd fA;
    VectorXd fb_eq;
    ffpar->equalities(false, fA, fb_eq);
    fx = ffpar->identity_denominator();
    sopt.snapshot_gap = 0;  // (only the feedback steps start from a snapshot)
    const Evaluation f0 = evaluate(*ffpar, fx, fpts, ff, quad, spec.threads);
    const double fscale = f0.objective > 0 && std::isfinite(f0.objective) ? 1.0 / f0.objective : 1.0;
    double fbest = f0.objective;
    bool any = false;
    for (int step = 1; step <= spec.feedforward.iterations; ++step) {
      if (cancelled()) break;
      const auto t0 = Clock::now();
      const sdp::FrequencyLmiProblem prob = build_problem(*ffpar, fx, fpts, ff, quad, fscale, false, spec.grid.hinf_margin, spec.threads);
      sopt.progress = [&](const sdp::IterationInfo& info) { report("feedforward", step, spec.feedforward.iterations, &info, fbest); };
      sdp::WarmStart warm;
      warm.x = fx;
      step_tolerances(step, spec.feedforward.iterations);
      const sdp::Result r = sdp::solve(prob, sopt, &warm);
      StepRecord rec = solver_record("feedforward", step, r, fscale);
      if (step_usable(prob, r, rec)) {
        const Evaluation ev = evaluate(*ffpar, r.x, fpts, ff, quad, spec.threads);
        rec.objective = ev.objective;
        rec.hinf_worst = ev.hinf_worst;
        rec.accepted = !any || ev.objective <= fbest;
        if (rec.accepted) {
          fbest = ev.objective;
          fx = r.x;
          any = true;
        }
      }
      rec.time_s = seconds_since(t0);
      res.history.push_back(rec);
      if (!rec.accepted) break;
    }
    if (any) {
      res.feedforward = ffpar->to_factors(fx, ts, map);
      res.feedforward_objective = fbest;
    } else {
      res.message += (res.message.empty() ? "" : "; ") + std::string("feedforward step failed: no feedforward");
    }
  }

  // Analysis on the design and the check (measured) grid.
  if (options.analyse) {
    report("analysis", 0, 0, nullptr, best);
    std::vector<cd> zc;
    for (Eigen::Index k = 0; k < om_all.size(); ++k) zc.push_back(std::exp(cd(0, om_all(k) * ts)));
    const VectorXd quad_check = h2_weights(om_all, ts);
    std::vector<const Objective*> all_obj;
    for (const Objective& o : spec.objectives) all_obj.push_back(&o);
    if (res.feedforward)
      for (const Objective& o : spec.feedforward.objectives) all_obj.push_back(&o);
    std::vector<VectorXcd> wcheck;
    for (const Objective* o : all_obj) wcheck.push_back(evaluate_weight(o->weight, om_all));
    auto loop_values = [&](const StateSpace& K, const std::optional<StateSpace>& F, const std::vector<MatrixXcd>& P) {
      LoopValues lv;
      lv.K = evaluate_on(K, zc);
      if (F) lv.F = evaluate_on(*F, zc);
      for (size_t k = 0; k < zc.size(); ++k)
        lv.S.push_back((MatrixXcd::Identity(ny, ny) + P[k] * lv.K[k]).inverse());
      return lv;
    };
    auto point_metrics = [&](const StateSpace& K, const std::optional<StateSpace>& F, const std::vector<MatrixXcd>& P, double& h2,
                             double& hinf, std::string* where, std::vector<ChannelResponse>* check, std::vector<ChannelResponse>* design) {
      const LoopValues lv = loop_values(K, F, P);
      h2 = 0;
      hinf = 0;
      for (size_t o = 0; o < all_obj.size(); ++o) {
        const bool is_fb = o < spec.objectives.size();
        const std::vector<MatrixXcd> T = channel_on_grid(all_obj[o]->channel, P, lv, zc, res.preview_horizon);
        if (all_obj[o]->norm == Norm::H2 && is_fb) h2 += channel_h2(T, wcheck[o], quad_check);
        ChannelResponse cr;
        cr.channel = all_obj[o]->channel;
        cr.norm = all_obj[o]->norm;
        cr.frequencies = om_all;
        cr.singular_values = singular_value_rows(T);
        cr.bound = wcheck[o].cwiseAbs().cwiseInverse();
        for (size_t k = 0; k < T.size(); ++k) {
          const double v = cr.singular_values(static_cast<Eigen::Index>(k), 0) * std::abs(wcheck[o](static_cast<Eigen::Index>(k)));
          if (v > cr.peak_ratio) {
            cr.peak_ratio = v;
            cr.peak_frequency = om_all(static_cast<Eigen::Index>(k));
          }
        }
        if (cr.norm == Norm::Hinf && cr.peak_ratio > hinf) {
          hinf = cr.peak_ratio;
          if (where) *where = cr.channel + " at " + format_number(cr.peak_frequency) + " rad/s";
        }
        if (design) {
          ChannelResponse dr = cr;
          dr.frequencies = om;
          dr.singular_values.resize(static_cast<Eigen::Index>(didx.size()), cr.singular_values.cols());
          dr.bound.resize(static_cast<Eigen::Index>(didx.size()));
          dr.peak_ratio = 0;
          for (size_t k = 0; k < didx.size(); ++k) {
            dr.singular_values.row(static_cast<Eigen::Index>(k)) = cr.singular_values.row(didx[k]);
            dr.bound(static_cast<Eigen::Index>(k)) = cr.bound(didx[k]);
            const double v = dr.singular_values(static_cast<Eigen::Index>(k), 0) / dr.bound(static_cast<Eigen::Index>(k));
            if (v > dr.peak_ratio) {
              dr.peak_ratio = v;
              dr.peak_frequency = om(static_cast<Eigen::Index>(k));
            }
          }
          design->push_back(std::move(dr));
        }
        if (check) check->push_back(std::move(cr));
      }
      return lv;
    };
    auto min_pm = [](const std::vector<Margins>& ms) {
      double v = std::numeric_limits<double>::infinity();
      for (const Margins& m : ms) v = std::min(v, m.phase_margin_deg);
      return v;
    };
    // The points in parallel (each writes its own slot), merged in point order: the result does
    // not depend on the thread count.
    struct Outcome {
      PointReport report;
      std::optional<ReductionReport> reduction;
      std::string note, where;  ///< a reduction's failure; where the worst H∞ ratio is
      double hinf = 0;
      std::exception_ptr error;
    };
    std::vector<Outcome> out(pts.size());
    fdtune::detail::parallel_for(static_cast<int>(pts.size()), spec.threads, [&](int pi, int) {
      const size_t p = static_cast<size_t>(pi);
      Outcome& o = out[p];
      try {
        PointReport& pr = o.report;
        pr.name = pts[p].name;
        pr.scheduling_value = pts[p].value;
        pr.sigma = pts[p].sigma;
        pr.controller = minimal_realization(res.feedback.quotient(pts[p].sigma));
        if (res.feedforward) pr.feedforward = minimal_realization(res.feedforward->quotient(pts[p].sigma));
        const std::vector<MatrixXcd>& P = frf.operating_points[p].response;
        double h2 = 0, hinf = 0;
        std::string where;
        point_metrics(pr.controller, pr.feedforward, P, h2, hinf, &where, &pr.check_grid, &pr.design_grid);
        o.hinf = hinf;
        o.where = pr.name + "/" + where;
        const FrequencyResponse Pf = frf.response(p);
        const FrequencyResponse Kf = frequency_response(pr.controller, om_all);
        FrequencyResponse L = Pf;
        for (size_t k = 0; k < L.data.size(); ++k) L.data[k] = Pf.data[k] * Kf.data[k];
        const PoleCount pc = count_poles(pr.controller);
        const NyquistResult nq = nyquist_stability(L, spec.plant_unstable_poles + pc.unstable, pc.integrators);
        pr.stable = nq.stable;
        pr.closed_loop_unstable = nq.closed_loop_unstable;
        pr.margins = loop_at_a_time_margins(Pf, Kf);
        const SensitivityPeaks sp = sensitivity_peaks(Pf, Kf);
        pr.max_sensitivity = std::pow(10.0, sp.max_sensitivity_db / 20);
        pr.max_complementary = std::pow(10.0, sp.max_complementary_db / 20);
        if (spec.reduction_order > 0) {
          ReductionReport rr;
          rr.point = pr.name;
          rr.order_before = static_cast<int>(pr.controller.states());
          rr.objective_before = h2;
          rr.hinf_before = hinf;
          rr.min_phase_margin_before = min_pm(pr.margins);
          const PoleCount pk = count_poles(pr.controller);
          const Eigen::Index order = std::clamp<Eigen::Index>(spec.reduction_order, pk.unstable + pk.integrators, pr.controller.states());
          try {
            const BalancedTruncationResult bt = balanced_truncation(pr.controller, order);
            rr.order_after = static_cast<int>(bt.reduced.states());
            rr.error_bound = bt.error_bound;
            double h2r = 0, hinfr = 0;
            point_metrics(bt.reduced, pr.feedforward, P, h2r, hinfr, nullptr, nullptr, nullptr);
            rr.objective_after = h2r;
            rr.hinf_after = hinfr;
            const FrequencyResponse Kr = frequency_response(bt.reduced, om_all);
            rr.min_phase_margin_after = min_pm(loop_at_a_time_margins(Pf, Kr));
            FrequencyResponse Lr = Pf;
            for (size_t k = 0; k < Lr.data.size(); ++k) Lr.data[k] = Pf.data[k] * Kr.data[k];
            const PoleCount pr2 = count_poles(bt.reduced);
            rr.stable_after = nyquist_stability(Lr, spec.plant_unstable_poles + pr2.unstable, pr2.integrators).stable;
          } catch (const std::invalid_argument& e) {
            rr.order_after = rr.order_before;
            o.note = std::string("reduction at ") + pr.name + ": " + e.what();
          }
          o.reduction = rr;
        }
      } catch (...) {
        o.error = std::current_exception();
      }
    });
    for (Outcome& o : out) {
      if (o.error) std::rethrow_exception(o.error);
      if (o.hinf > res.worst_hinf_check) {
        res.worst_hinf_check = o.hinf;
        res.worst_hinf_where = o.where;
      }
      if (!o.note.empty()) res.message += (res.message.empty() ? "" : "; ") + o.note;
      if (o.reduction) res.reduction.push_back(*o.reduction);
      res.points.push_back(std::move(o.report));
    }
  }
  res.total_time_s = seconds_since(t_start);
  return res;
}

// ---------------------------------------------------------------------------------------------

nlohmann::json to_json(const LpvFactors& f) {
  nlohmann::json j;
  j["schema"] = "fdtune.lpv/1";
  j["sample_time"] = f.sample_time;
  j["scheduling"] = {{"variable", f.scheduling.variable}, {"center", f.scheduling.center}, {"half_range", f.scheduling.half_range}};
  j["degree"] = f.degree();
  j["A"] = matrix_to_json(f.A);
  j["B"] = matrix_to_json(f.B);
  j["C_X"] = nlohmann::json::array();
  j["C_Y"] = nlohmann::json::array();
  for (const MatrixXd& m : f.CX) j["C_X"].push_back(matrix_to_json(m));
  for (const MatrixXd& m : f.CY) j["C_Y"].push_back(matrix_to_json(m));
  j["D1"] = matrix_to_json(f.D1);
  j["D2"] = matrix_to_json(f.D2);
  return j;
}

LpvFactors lpv_factors_from_json(const nlohmann::json& j) {
  if (!j.is_object()) throw_invalid("lpv", "expected an object");
  if (j.value("schema", std::string()) != "fdtune.lpv/1") throw_invalid("schema", "expected \"fdtune.lpv/1\"");
  LpvFactors f;
  f.sample_time = j.at("sample_time").get<double>();
  f.scheduling.variable = j.at("scheduling").at("variable").get<std::string>();
  f.scheduling.center = j.at("scheduling").at("center").get<double>();
  f.scheduling.half_range = j.at("scheduling").at("half_range").get<double>();
  f.A = matrix_from_json(j.at("A"), "A");
  f.B = matrix_from_json(j.at("B"), "B");
  for (size_t i = 0; i < j.at("C_X").size(); ++i) f.CX.push_back(matrix_from_json(j["C_X"][i], "C_X[" + std::to_string(i) + "]"));
  for (size_t i = 0; i < j.at("C_Y").size(); ++i) f.CY.push_back(matrix_from_json(j["C_Y"][i], "C_Y[" + std::to_string(i) + "]"));
  f.D1 = matrix_from_json(j.at("D1"), "D1");
  f.D2 = matrix_from_json(j.at("D2"), "D2");
  if (f.CX.empty() || f.CX.size() != f.CY.size()) throw_invalid("C_X", "C_X and C_Y need the same, nonzero number of terms");
  return f;
}

nlohmann::json to_json(const DesignResult& r) {
  using nlohmann::json;
  json j;
  j["schema"] = DesignResult::kSchema;
  j["status"] = to_string(r.status);
  j["message"] = r.message;
  j["min_gamma"] = number_or_null(r.min_gamma);
  j["preview_horizon"] = r.preview_horizon;
  j["initial_objective"] = r.initial_objective;
  j["objective"] = r.objective;
  j["feedforward_objective"] = r.feedforward_objective;
  j["total_time_s"] = r.total_time_s;
  j["worst_hinf_check"] = r.worst_hinf_check;
  j["worst_hinf_where"] = r.worst_hinf_where;
  if (r.initial_controller.D.size() > 0) j["initial_controller"] = fdtune::to_json(r.initial_controller);
  j["feedback"] = r.feedback.A.size() || r.feedback.D1.size() ? to_json(r.feedback) : json(nullptr);
  j["feedforward"] = r.feedforward ? to_json(*r.feedforward) : json(nullptr);
  j["history"] = json::array();
  for (const StepRecord& s : r.history)
    j["history"].push_back({{"stage", s.stage}, {"step", s.step}, {"solver_status", sdp::to_string(s.solver_status)},
                            {"objective", s.objective}, {"convex_bound", number_or_null(s.convex_bound)}, {"hinf_worst", s.hinf_worst},
                            {"min_gamma", number_or_null(s.min_gamma)}, {"solver_iterations", s.solver_iterations},
                            {"time_s", s.time_s}, {"accepted", s.accepted}, {"near_optimal", s.near_optimal}, {"solver_gap", s.solver_gap}});
  auto vec = [](const VectorXd& v) { return json(std::vector<double>(v.data(), v.data() + v.size())); };
  j["design_frequencies_rad_s"] = vec(r.design_frequencies);
  j["check_frequencies_rad_s"] = vec(r.check_frequencies);
  auto channels = [&](const std::vector<ChannelResponse>& cs) {
    json a = json::array();
    for (const ChannelResponse& c : cs)
      a.push_back({{"channel", c.channel}, {"norm", to_string(c.norm)}, {"singular_values", matrix_to_json(c.singular_values)},
                   {"bound", vec(c.bound)}, {"peak_ratio", c.peak_ratio}, {"peak_rad_s", c.peak_frequency}});
    return a;
  };
  j["operating_points"] = json::array();
  for (const PointReport& p : r.points) {
    json pj;
    pj["name"] = p.name;
    pj["scheduling_value"] = p.scheduling_value;
    pj["sigma"] = p.sigma;
    pj["controller"] = fdtune::to_json(p.controller);
    pj["feedforward"] = p.feedforward ? fdtune::to_json(*p.feedforward) : json(nullptr);
    pj["stable"] = p.stable;
    pj["closed_loop_unstable"] = p.closed_loop_unstable;
    pj["max_sensitivity"] = p.max_sensitivity;
    pj["max_complementary"] = p.max_complementary;
    pj["margins"] = json::array();
    for (size_t c = 0; c < p.margins.size(); ++c) {
      const Margins& m = p.margins[c];
      pj["margins"].push_back({{"channel", c + 1}, {"gain_margin_db", number_or_null(m.gain_margin_db)},
                               {"phase_margin_deg", number_or_null(m.phase_margin_deg)},
                               {"crossover_rad_s", number_or_null(m.crossover_rad_s)},
                               {"delay_margin_samples", number_or_null(m.delay_margin_samples)}});
    }
    pj["design_grid"] = channels(p.design_grid);
    pj["check_grid"] = channels(p.check_grid);
    j["operating_points"].push_back(pj);
  }
  j["reduction"] = json::array();
  for (const ReductionReport& rr : r.reduction)
    j["reduction"].push_back({{"point", rr.point}, {"order_before", rr.order_before}, {"order_after", rr.order_after},
                              {"error_bound", number_or_null(rr.error_bound)}, {"objective_before", rr.objective_before},
                              {"objective_after", rr.objective_after}, {"hinf_before", rr.hinf_before}, {"hinf_after", rr.hinf_after},
                              {"min_phase_margin_before", number_or_null(rr.min_phase_margin_before)},
                              {"min_phase_margin_after", number_or_null(rr.min_phase_margin_after)}, {"stable_after", rr.stable_after}});
  return j;
}

}  // namespace fdtune::synthesis
