#pragma once
// Structured mode: the frequency-sampled LMIs of the data-driven synthesis (robotic-arm paper,
// eq. 25 and 30), solved with the Newton system reduced to the shared controller parameters.
//
// At sample k (operating point p, frequency z_k) the controller factors are
//   U_k = [X(z_k); Y(z_k)]  ((nu+ny) × ny, complex),  column b of U_k = Θ_b a_kb,
// with real parameter matrices Θ_b ((nu+ny) × d_b) and basis values a_kb = lift_{p,b} β_kb.
// The shared vector x stacks vec(Θ_0), vec(Θ_1), ... (column-major), then γ in min-γ form.
// Each LMI block of the sample is
//   F = F0 + T11 + [0 | K U_k] + [0 | K U_k]^H ⪰ 0   ((nz+ny) × (nz+ny) Hermitian)
// with T11 (top-left nz×nz) = Γ_k (H2: local Hermitian, objective weight·tr Γ_k), I (H∞) or
// γ I (H∞ in min-γ form). See docs/SOLVER.md.

#include "fdtune/engine/sdp/problem.h"
#include "fdtune/engine/sdp/solver.h"

#include <Eigen/Dense>

#include <vector>

namespace fdtune::sdp {

enum class LmiKind { H2, Hinf };

struct LmiBlock {
  LmiKind kind = LmiKind::H2;
  int nz = 0;           ///< rows of N (performance channels)
  double weight = 0;    ///< H2: objective weight w_k ≥ 0 on tr Γ_k (quadrature weight)
  Eigen::MatrixXcd K;   ///< (nz+ny) × (nu+ny)
  Eigen::MatrixXcd F0;  ///< (nz+ny) × (nz+ny) Hermitian constant
};

/// The block of eq. (25b) (H2) or (30) (H∞) from augmented-plant values at z_k:
/// G11 (nz×ny), G12 (nz×nu), G22 (ny×nu) and Φc = Yc − G22 Xc (ny×ny). With Φ = Y − G22 X:
/// N = G11 Φ + G12 X, Q = Φ^*Φc + Φc^*Φ − Φc^*Φc, i.e. K = [G12 − G11 G22, G11; −Φc^* G22, Φc^*],
/// F0 = diag(0, −Φc^*Φc).
LmiBlock make_lmi_block(LmiKind kind, const Eigen::MatrixXcd& G11, const Eigen::MatrixXcd& G12,
                        const Eigen::MatrixXcd& G22, const Eigen::MatrixXcd& Phi_c, double weight = 0.0);

/// Congruence scaling D F D ⪰ 0 ⇔ F ⪰ 0 with D = diag(a I_nz, s I_ny), s = 1/phi_c_norm (σ̄(Φc);
/// 1 if not positive and finite) and, for an H2 block with weight w > 0, a = √w and the weight set
/// to 1 (w tr Γ = tr Γ' with Γ' = wΓ). Same feasible set and optimum; Q comes to order one at
/// every frequency, which the interior-point iterations need on dense grids.
void scale_lmi_block(LmiBlock& block, double phi_c_norm);

struct FrequencyLmiProblem {
  int nu = 0, ny = 0;              ///< X is nu × ny, Y is ny × ny
  std::vector<int> column_params;  ///< d_b for each of the ny columns
  struct Point {
    std::vector<Eigen::MatrixXcd> basis;         ///< per column: K_p × e_b, row k = β_kb^T
    std::vector<Eigen::MatrixXd> lift;           ///< per column: d_b × e_b real
    std::vector<std::vector<LmiBlock>> samples;  ///< per sample (K_p of them): its blocks
  };
  std::vector<Point> points;
  Eigen::MatrixXd A_eq;            ///< equalities A_eq x = b_eq on the parameters (may be 0 rows)
  Eigen::VectorXd b_eq;
  /// Min-γ form (phase I, infeasibility measure): H∞ blocks get γ I, objective γ, H2 blocks are
  /// left out; γ is appended to x.
  bool minimize_gamma = false;
};

/// Number of controller parameters Σ_b (nu+ny)·d_b (without γ).
int num_params(const FrequencyLmiProblem& problem);

/// Throws std::invalid_argument naming the field (sizes, non-finite data, non-Hermitian F0,
/// negative weights, inconsistent equalities). The points are checked on `threads` threads; the
/// error reported is the first in point order.
void validate(const FrequencyLmiProblem& problem, int threads = 1);

/// Solves with the structured interior-point method. Result::x holds the parameters (and γ in
/// min-γ form); Result::local[j] the Γ of block j (blocks numbered point by point, sample by
/// sample, in LmiBlock order). If the LMIs are infeasible, the min-γ problem is solved as
/// well and Result::min_gamma is set (γ* > 1 measures how far the H∞ specification is off).
/// Warm start: WarmStart::x in the same parameter layout (and local/Z from a previous Result).
Result solve(const FrequencyLmiProblem& problem, const Options& options = {}, const WarmStart* warm = nullptr);

/// U_k = [X(z_k); Y(z_k)] for every sample (points in order) at parameters x.
std::vector<Eigen::MatrixXcd> controller_factors(const FrequencyLmiProblem& problem, const Eigen::VectorXd& x);

/// λ_min(F_j) / max(1, ‖F_j‖₂) of every block at (x, Γ) from a Result — the scaled feasibility check.
std::vector<double> scaled_min_eigenvalues(const FrequencyLmiProblem& problem, const Result& result);

/// The exact problem the structured solver solves, in SDPA form: equalities removed by
/// x = x_p + N z, Hermitian blocks embedded as [Re, −Im; Im, Re]. Variables: z, then the
/// 9 (nz²) real parameters of every Γ_k. objective_offset = c^T x_p.
struct SdpaExport {
  SdpaProblem sdpa;
  Eigen::MatrixXd N;       ///< num_params × dim z (orthonormal columns)
  Eigen::VectorXd x_p;     ///< particular solution of the equalities
};
SdpaExport to_sdpa(const FrequencyLmiProblem& problem);

/// Lifted SDPA form for sparse-Schur solvers (sdpa): per sample, free variables for the 2(nu+ny)ny
/// real numbers of U_k tied to the parameters by two-sided linear inequalities (a diagonal
/// block), the parameters themselves and the equalities (also as pairs). Same optimum.
SdpaProblem to_sdpa_lifted(const FrequencyLmiProblem& problem);

}  // namespace fdtune::sdp
