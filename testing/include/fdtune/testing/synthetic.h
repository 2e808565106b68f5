#pragma once
// Synthetic frequency-sampled synthesis instances for tests and benchmarks (fdtune::testing): a plant family
// whose resonances shift with the scheduling variable σ, the fixed controller basis of the
// robotic-arm paper (eq. 26-28: one bidiagonal chain per output, B = ones per chain), each
// chain's basis orthonormalised over the grid, LPV affine in σ, Φc from an initial PI-type
// controller inside the parametrisation, H2 blocks (G_d, eq. 23a) and H∞ blocks (G_v, eq. 23b),
// integral action Y(1) = 0 as equalities.

#include "fdtune/engine/sdp/frequency_lmi.h"

#include <Eigen/Dense>

#include <vector>

namespace fdtune::sdp {

struct SyntheticOptions {
  int outputs = 3;                ///< plant size (1 = SISO, 3 = 3×3)
  int points = 3;                 ///< operating points (σ evenly spaced in [-1, 1])
  int frequencies = 100;          ///< log-spaced samples per point
  int chain_order = 6;            ///< states per output chain (controller order = outputs × chain_order)
  bool lpv = true;                ///< C affine in σ (eq. 26)
  bool h2 = true, hinf = true;    ///< which blocks to generate
  bool integral_action = true;    ///< Y(1) = 0 for every σ
  double hinf_gain = 1.0;         ///< scales W2 of the robustness bound |W2 T|∞ ≤ 1
  /// If > 0, adds an H∞ block |w S|∞ ≤ 1 on the sensitivity S = (I + P K)^-1 with constant w;
  /// w > 1 asks |S| < 1 at every frequency, which Bode's integral forbids (infeasible instance).
  double sensitivity_weight = 0.0;
  /// Congruence-scale every block as the design does (D F D, D = diag(√w I, I/σ̄(Φc)); the H2
  /// objective weight moves into Γ): the same optimum, far better conditioned iterations.
  bool scale_blocks = false;
  double sample_time = 1e-3;      ///< s
  unsigned seed = 1234;           ///< plant coupling directions
};

struct SyntheticInstance {
  FrequencyLmiProblem problem;
  Eigen::VectorXd initial_params;   ///< parameters of the initial controller (Xc, Yc): feasible for the equalities
  std::vector<double> sigma;        ///< scheduling value of each point
  Eigen::VectorXd omega;            ///< grid, rad/s
};

SyntheticInstance make_synthetic_instance(const SyntheticOptions& options);

}  // namespace fdtune::sdp
