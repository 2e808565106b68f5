#pragma once
// Interior-point solver options and results shared by the generic (SDPA) and the structured
// (frequency-sampled LMI) modes. See docs/SOLVER.md.

#include <Eigen/Dense>

#include <atomic>
#include <complex>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace fdtune::sdp {

/// Reusable solver storage. Solves given the same Workspace (Options::workspace) keep their
/// per-block matrices allocated from one solve to the next (a design's steps) instead of
/// allocating them again (about 350 MB at the paper's size). One solve at a time per Workspace.
class Workspace {
 public:
  Workspace();
  ~Workspace();
  Workspace(const Workspace&) = delete;
  Workspace& operator=(const Workspace&) = delete;
  /// The storage of the structured and the generic mode; usable only inside the engine, whose
  /// sources define them (not part of the API).
  auto& structured();
  auto& generic();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

enum class Status {
  Optimal,            ///< gap and residuals below tolerance
  Infeasible,         ///< the LMIs have no solution (dual certificate); see Result::min_gamma
  Unbounded,          ///< the objective is unbounded below (primal ray)
  IterationLimit,     ///< max_iterations reached
  TimeLimit,          ///< time_limit_s reached
  Cancelled,          ///< the cancellation token was set
  NumericalTrouble,   ///< Newton matrix singular, non-finite values or collapsing steps
};

/// "optimal", "infeasible", "unbounded", "iteration_limit", "time_limit", "cancelled",
/// "numerical_trouble".
std::string to_string(Status status);

/// One line of progress, passed to Options::progress after every iteration.
struct IterationInfo {
  int iteration = 0;
  double primal_objective = 0, dual_objective = 0;
  double primal_residual = 0, dual_residual = 0;  ///< relative
  double gap = 0;                                 ///< relative |p - d| / (1 + |p| + |d|)
  double mu = 0;                                  ///< Σ tr(S Z) / Σ n_j
  double step_primal = 0, step_dual = 0;
  double elapsed_s = 0;
};

/// The largest Options::threads accepted.
constexpr int kMaxThreads = 1024;

/// All solver settings with their defaults. Every solve checks them first (validate).
struct Options {
  double gap_tolerance = 1e-8;         ///< relative duality gap (finite, > 0)
  double feasibility_tolerance = 1e-8; ///< relative primal and dual residuals (finite, > 0)
  /// > 0: the relative dual residual's tolerance instead of feasibility_tolerance (the primal
  /// one stays), for a solve whose x matters but not how tight its dual certificate is.
  double dual_feasibility_tolerance = 0;
  /// Infeasibility and unboundedness certificates' relative tolerance (finite, > 0).
  double infeasibility_tolerance = 1e-8;
  int max_iterations = 100;            ///< ≥ 1
  double time_limit_s = 1e30;          ///< wall time, s (> 0; infinity: none)
  int threads = 1;                     ///< worker threads, 0..kMaxThreads (0: one; results do not depend on it)
  double step_fraction = 0.95;         ///< fraction of the step to the cone boundary, in (0, 1)
  /// Structured mode: SIMD kernels across batches of samples of the same structure (false:
  /// block by block; same formulas, kept as the reference path for tests and benchmarks).
  bool batched = true;
  Workspace* workspace = nullptr;      ///< reusable storage (nullptr: allocated for this solve)
  std::function<void(const IterationInfo&)> progress;  ///< called after each iteration
  const std::atomic<bool>* cancel = nullptr;           ///< polled in every work chunk
  /// A centrality correction when the corrector's step is short (< 0.6): the blocks that limit
  /// it get a corrected target and the direction is solved again (Gondzio's corrector for HKM;
  /// docs/SOLVER.md). Fewer iterations at the price of one more pass over the blocks.
  bool centrality_correction = true;
  /// If > 0: Result::snapshot keeps the first iterate whose relative gap and residuals are all
  /// ≤ this — a well-centred interior point, the warm start for a nearby problem (the next
  /// convex step of a design). The final iterate sits on the boundary of the feasible set and is
  /// a poor start for anything but the same problem. Finite, ≥ 0.
  double snapshot_gap = 0;
};

/// Throws std::invalid_argument naming the first setting out of its range and its value
/// ("options.gap_tolerance: must be finite and > 0, got -1").
void validate(const Options& options);

/// A previous solution to start from (the design iterates). Empty members are ignored.
struct WarmStart {
  Eigen::VectorXd x;                   ///< shared variables (problem's x layout)
  std::vector<Eigen::VectorXd> local;  ///< per block local variables (may be empty)
  std::vector<Eigen::MatrixXcd> Z;     ///< per block dual matrices (may be empty)
};

/// Outcome of a solve. Objectives in the "minimise c^T x" convention (SDPA's).
struct Result {
  Status status = Status::NumericalTrouble;
  Eigen::VectorXd x;                   ///< shared variables
  std::vector<Eigen::VectorXd> local;  ///< local variables per block (empty vector if none)
  std::vector<Eigen::MatrixXcd> Z;     ///< dual matrices per block (for warm starts)
  /// The iterate kept by Options::snapshot_gap (empty if off or never reached), in the layout of
  /// x, local and Z above.
  WarmStart snapshot;
  double objective = 0;                ///< primal objective c^T x (+ offset)
  double dual_objective = 0;
  double primal_residual = 0, dual_residual = 0, gap = 0;  ///< relative, as in IterationInfo
  int iterations = 0;
  int corrections = 0;                 ///< centrality corrections kept (Options::centrality_correction)
  double wall_time_s = 0;
  double newton_time_s = 0;            ///< time spent forming and solving Newton systems
  /// Structured mode: when infeasible, the smallest γ with [γI, N; N^*, Q] ⪰ 0 (phase I);
  /// NaN if not computed.
  double min_gamma = std::numeric_limits<double>::quiet_NaN();
  std::string message;                 ///< human-readable detail for non-optimal statuses
};

}  // namespace fdtune::sdp
