#pragma once
// Internal: one solve of the interior-point core (run_ipm) as an object whose methods are the
// phases of an iteration: start, residuals, Newton system, direction, step length, correction.
// The solve's state lives in members; the per-block storage in the Workspace. See docs/SOLVER.md.

#include "ipm_core.h"

#include <atomic>
#include <chrono>
#include <functional>
#include <utility>
#include <vector>

namespace fdtune::sdp::detail {

/// The thresholds of the iteration (fixed numbers; those a caller may change are Options).
namespace ipm_constants {
/// Centrality correction: tried when the corrector's shorter step (times step_fraction) is below
/// kCorrectBelow; it aspires to kCorrectBy more and moves the trial point's complementarity
/// eigenvalues into [kCorrectMin, kCorrectMax] times the target. (kCorrectBelow 0.6, 0.7, 0.8:
/// 23, 24, 23 iterations for the paper-size step and 129, -, 125 for the paper-size design; 0.6
/// runs the fewest extra passes.)
constexpr double kCorrectBelow = 0.6, kCorrectBy = 0.2, kCorrectMin = 0.1, kCorrectMax = 10.0;
/// Not when more than max(kCorrectFew, blocks / kCorrectShare) blocks fall short: the step is then
/// short everywhere, not held back by a few blocks.
constexpr int kCorrectFew = 64, kCorrectShare = 20;
/// A run counts as stalled when in kStallWindow iterations none of the gap, the residuals above
/// their tolerance, μ and the infeasibility ratio fell below kProgressFactor times its best value.
constexpr int kStallWindow = 5;
constexpr double kProgressFactor = 0.9;
/// Steps of at most kCollapsedStep (both) in kCollapsedRuns iterations in a row: "steps collapsed".
constexpr double kCollapsedStep = 1e-12;
constexpr int kCollapsedRuns = 3;
/// The residual pass runs apart from a fused Newton assembly when the last iterate was within
/// this factor of every tolerance (the gap falls ~10× per iteration near the end, so the
/// iteration may stop and the assembly would be wasted).
constexpr double kFuseNear = 30;
/// Batches per work unit (fixed, so that the decomposition does not depend on the thread count).
constexpr int kUnitBatches = 4;
/// The step-length pilot: at most this many batches (and at most a quarter of them).
constexpr int kPilotBatches = 32;
/// A Newton matrix M whose Cholesky fails (singular to working precision, as it becomes near the
/// optimum of a badly scaled problem or with linearly dependent constraint matrices) is
/// equilibrated to D M D with unit diagonal and shifted by each of kRecoveryShifts in turn until
/// its Cholesky succeeds (a shift relative to each variable's own diagonal entry, where a shift
/// relative to the largest would swamp the small ones); every Newton solve of that iteration
/// then refines its solution against M itself (at most kRefineSteps steps, while the residual
/// falls by a factor kRefineGain or more).
constexpr double kRecoveryShifts[] = {1e-14, 1e-12, 1e-10, 1e-8, 1e-6};
constexpr int kRefineSteps = 10;
constexpr double kRefineGain = 0.5;
/// Warm start: S (and a given Z) lifted to at least kWarmFloor (1 + max |λ|) in its eigenvalues;
/// without a Z, Z = kWarmZFactor · s_scale · z_scale · S^-1.
constexpr double kWarmFloor = 1e-3, kWarmZFactor = 1e-4;
/// Cold start S = s I, Z = z I with s, z = kStartScale times CSDP's norms rule.
constexpr double kStartScale = 10.0;
}  // namespace ipm_constants

template <typename Scalar>
class InteriorPoint {
 public:
  InteriorPoint(const CoreProblem<Scalar>& problem, const Options& options, const WarmStart* warm,
                Workspace<Scalar>& ws);
  InteriorPoint(const InteriorPoint&) = delete;
  InteriorPoint& operator=(const InteriorPoint&) = delete;
  Result run();

 private:
  using Clock = std::chrono::steady_clock;
  using Field = typename BatchKernels<Scalar>::Field;
  using StepTest = typename BatchKernels<Scalar>::StepTest;
  static constexpr int kBatchSize = BatchKernels<Scalar>::kBatch;

  // ---- start (interior_point_start.cpp) -------------------------------------------------
  void plan_batches();
  void allocate();
  void allocate_group(int g);
  /// The constant terms F(offset) and the data norms; sets norm_f0_, norm_c_, s_scale_, z_scale_.
  void data_norms();
  void norm_ratios(double& max_fi, double& max_ratio) const;
  void start();
  void start_group(int g, bool warm_x);
  /// The current iterate (x, l, Z) copied out of the workspace.
  void capture(Eigen::VectorXd& x, std::vector<Eigen::VectorXd>& local, std::vector<Eigen::MatrixXcd>& Zs);
  /// The last step's update where the loop stopped before a residual pass applied it.
  void finish();

  // ---- residuals and Newton system (interior_point.cpp) ---------------------------------
  /// The residual pass (with the pending update); false if the loop stops.
  bool residuals();
  void residual_group(int g);
  void update_group(int g);
  /// Objectives, residuals, progress report and the stopping tests; false if the loop stops.
  bool measure();
  /// Whether the run stalled (no progress in kStallWindow iterations).
  bool stalled(double gap, double pres, double dres, double mu, double cert);
  bool newton_system();
  void schur_group(int g);
  bool factor_newton();
  /// The equilibrated and shifted factorisation when M's own fails; false if none succeeds.
  bool recover_newton();
  /// M^-1 r from the factorisation (refined against M after a recovery).
  Eigen::VectorXd solve_newton(const Eigen::VectorXd& r) const;

  // ---- direction and step (interior_point_step.cpp) -------------------------------------
  /// Predictor, corrector, centrality correction and the step; false if the loop stops.
  bool take_step();
  /// The direction for target T (dZ = herm(T - S^-1 dS Z)): its right-hand side, dx and du.
  void direction(bool predictor, double target);
  void direction_group(int g, bool predictor, double target);
  void forward_dx();
  /// The second half of the direction for group g, block by block (dl, dS, dZ; aff).
  void back_group(int g, bool predictor);
  /// A batch's second half: batched (with the step test if given) or block by block; false if
  /// block by block (the test then is the caller's).
  bool back_batch(int g0, int count, bool predictor, double target, const StepTest* test);
  /// The second half of the direction and the step lengths, in one pass over the blocks.
  void back_steps(bool predictor, double target, double cap, double& alpha_p, double& alpha_d,
                  std::vector<int>* below = nullptr);
  /// Lowers a to block j's exact step if the block fails the Cholesky test at a; true if lowered.
  bool limit(int j, bool dual, double& a);
  /// Forms the direction of block j's batch before the pass (once per back_steps).
  void form(int j, bool predictor, double target);
  /// The smallest of the steps below start_p_, start_d_ and their blocks.
  void take_min(const std::vector<double>& ap, const std::vector<int>& jp, const std::vector<double>& ad,
                const std::vector<int>& jd);
  void pilot_steps(bool predictor, double target);
  void unit_steps(bool predictor, double target, std::vector<int>* below);
  /// The blocks of the batch [g0, g0 + count) that fail at the aspired steps, block by block.
  void below_group(int g0, int count, std::vector<int>& below) const;
  /// Gondzio's centrality correction of the corrector's direction (kept if the steps grow).
  void correct(double target, const std::vector<int>& cand, double& alpha_p, double& alpha_d);
  /// The corrections of the candidate blocks (use[c] = 0 where there is none).
  void correction_terms(double target, const std::vector<int>& cand, double alpha_p, double alpha_d,
                        std::vector<Mat<Scalar>>& Wc, std::vector<char>& use);
  void apply_correction(int j, const Mat<Scalar>& W, Eigen::VectorXd* r);
  /// The direction (dS, dZ, dl) of every block saved (save) or put back.
  void keep_direction(bool save);

  // ---- work decomposition --------------------------------------------------------------
  double elapsed() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }
  bool poll();
  std::pair<int, int> unit_batches(int unit) const {
    return {unit * ipm_constants::kUnitBatches, std::min(nbatches_, (unit + 1) * ipm_constants::kUnitBatches)};
  }
  std::pair<int, int> unit_groups(int unit) const {
    const auto [b0, b1] = unit_batches(unit);
    return {bstart_[b0], bstart_[b1]};
  }
  /// per_unit(unit, begin, end) for every work unit (its groups [begin, end)), in parallel.
  void for_units(const std::function<void(int unit, int begin, int end)>& per_unit);
  /// fn(g0, count) for each batch of a unit.
  void each_batch(int unit, const std::function<void(int, int)>& fn) const;
  /// The batches: `batched(g0, count)` does them, or returns false and `per_group` runs for each group.
  void for_batches(const std::function<bool(int, int)>& batched, const std::function<void(int)>& per_group);
  void for_groups(const std::function<void(int)>& per_group);

  const CoreProblem<Scalar>& prob_;
  const Options& opt_;
  const WarmStart* warm_;
  Workspace<Scalar>& ws_;
  const CoordinateMap& map_;
  const BatchKernels<Scalar>* kern_;
  const Clock::time_point t0_;
  const int m_, nb_, ng_;
  int threads_ = 1;
  double dres_tolerance_ = 0;
  // Batches [bstart_[i], bstart_[i + 1]) of at most kBatchSize groups and work units of
  // kUnitBatches batches.
  std::vector<int> bstart_, group_batch_, block_group_;
  int nbatches_ = 0, units_ = 0;
  std::vector<char> in_lanes_;  ///< blocks whose state the kernels keep in ws.lanes
  std::atomic<bool> cancelled_{false};
  std::function<bool()> poll_fn_;
  double total_n_ = 0, max_n_ = 0, norm_f0_ = 0, norm_c_ = 0, s_scale_ = 0, z_scale_ = 0;

  Result res_;
  int it_ = 0;
  double newton_time_ = 0, fused_time_ = 0, mu_ = 0;
  int bad_steps_ = 0, last_progress_ = 0;
  double best_vals_[5];
  double ap_ = 0, ad_ = 0;
  // The update S += α_p dS, Z += α_d dZ, l += α_p dl of an iteration is applied by the next
  // residual pass (one pass over the blocks fewer; with a fused assembly that pass is part of it);
  // updated_ marks the batches it has done.
  bool pending_ = false;
  double step_[2] = {0, 0};
  std::vector<char> updated_;
  std::vector<char> chol_ok_, hll_ok_;  ///< per block: 0 where a Cholesky failed this iteration
  bool fused_ = false, fuse_residual_ = false;
  /// Set by recover_newton for this iteration: M_llt holds D M D + δ I, D = newton_scale_.
  bool newton_recovered_ = false;
  Eigen::VectorXd newton_scale_;

  // Step-length search state.
  int limiting_p_ = -1, limiting_d_ = -1;  ///< the blocks that limited the last primal and dual steps
  int exact_steps_[2] = {-1, -1};  ///< exact steps the last predictor's / corrector's test computed (-1: none yet)
  int kind_limiting_[2][2] = {{-1, -1}, {-1, -1}};  ///< blocks that limited the last predictor's / corrector's steps
  std::atomic<int> n_exact_{0};
  std::vector<int> formed_;  ///< the batches whose direction back_steps formed before its pass
  double start_p_ = 0, start_d_ = 0, aspire_p_ = 0, aspire_d_ = 0;
  std::vector<Eigen::VectorXd> rgc_;  ///< the correction's group right-hand sides (zero but where used)
};

}  // namespace fdtune::sdp::detail
