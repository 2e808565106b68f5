#pragma once
// Data-driven LPV 2DoF synthesis from FRFs (robotic-arm paper Section 5, eq. 11-39, Remarks 3-4;
// preview horizon of the elastic-joint paper, Figs. 4 and 6). See docs/DESIGN_SPEC.md.
//
// Feedback: K(σ) = X(σ) Y(σ)⁻¹ with X = [A, B; C_X(σ), D1], Y = [A, B; C_Y(σ), D2] (eq. 26),
// C(σ) = Σ_i σ^i C_i, fixed A, B (eq. 28). Each convex step solves eq. 18 via the blocks of
// eq. 23/25/30 around Φ_c of the previous controller (Remark 4); the first K_c is the spec's initial
// controller, least-squares fitted into the parametrisation. Feedforward: F(σ) = N D⁻¹ from eq. 36-39
// with D_c = I; with preview N_a the feedback loop sees r(t) = r_ahead(t − N_a) and F sees r_ahead.

#include "fdtune/engine/analysis.h"
#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"
#include "fdtune/engine/sdp/solver.h"
#include "fdtune/engine/synthesis/spec.h"

#include <atomic>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

namespace fdtune::sdp {
struct FrequencyLmiProblem;
}  // namespace fdtune::sdp

namespace fdtune::synthesis {

/// σ = (value − center)/half_range (robust controllers: degree 0, σ ignored).
struct SchedulingMap {
  std::string variable;
  double center = 0, half_range = 1;
  double sigma(double value) const { return (value - center) / half_range; }
};

/// An LPV right-factor pair in the form of eq. 26 and its quotient of eq. 29.
/// Dimensions (n = Σ chain orders, nin = ny inputs of the quotient, nout outputs):
/// A n×n, B n×nin, C_X[i] nout×n, C_Y[i] nin×n (i = 0..degree), D1 nout×nin, D2 nin×nin.
struct LpvFactors {
  MatrixXd A, B;
  std::vector<MatrixXd> CX, CY;
  MatrixXd D1, D2;
  double sample_time = 0;
  SchedulingMap scheduling;
  int degree() const { return static_cast<int>(CX.size()) - 1; }
  /// Quotient X Y⁻¹ at normalised σ (eq. 29), order n (not minimal).
  StateSpace quotient(double sigma) const;
  /// Same at a scheduling value (σ from `scheduling`).
  StateSpace at_value(double value) const { return quotient(scheduling.sigma(value)); }
};

/// How a design ended. With Converged, IterationLimit, ObjectiveRose, StepFailed and NotCertified
/// the result holds the best feedback controller found; FeedforwardFailed has that controller but no
/// feedforward; Infeasible and SolverFailure have no controller; Cancelled has the best controller
/// if a feedback step finished before the cancellation.
enum class DesignStatus {
  Converged,          ///< the objective's relative decrease fell below iterations.relative_tolerance
  IterationLimit,     ///< iterations.max feedback steps, the last still decreasing the objective
  ObjectiveRose,      ///< a feedback step's true objective rose above the best: that step rejected, the best kept
  StepFailed,         ///< a convex step after the first of its stage gave no usable solution (its solver_status in history): the best kept
  FeedforwardFailed,  ///< feedforward requested but its first step gave no usable solution: no feedforward
  Infeasible,         ///< the first feedback step is infeasible: see min_gamma
  Cancelled,          ///< DesignOptions::cancel was set
  SolverFailure,      ///< the first feedback step ended with iteration_limit / numerical_trouble / ... unusable
  /// grid.certify: the kept feedback controller's (or feedforward's) H∞ constraints exceed
  /// 1 + grid.certify_tolerance on a measured sample: no step of its stage met them within
  /// grid.certify_rounds re-solves (DesignResult::certification: where). The best uncertified
  /// controller is kept; a certified one is always preferred to an uncertified one, whatever the
  /// objectives. Replaces Converged, IterationLimit and ObjectiveRose (the message keeps them).
  NotCertified,
};
/// "converged", "iteration_limit", "objective_rose", "step_failed", "feedforward_failed",
/// "infeasible", "cancelled", "solver_failure", "not_certified".
std::string to_string(DesignStatus status);
/// One line on what the status means for the result (the JSON's `status_meaning`, the CLI's output).
std::string meaning(DesignStatus status);

/// One convex step of the history.
struct StepRecord {
  std::string stage;                 ///< "feedback" or "feedforward"
  int step = 0;                      ///< 1-based within the stage
  sdp::Status solver_status = sdp::Status::NumericalTrouble;
  double objective = 0;              ///< true sampled objective of the step's controller (mean over points)
  double convex_bound = 0;           ///< the convex step's optimum (upper bound, same units)
  double hinf_worst = 0;             ///< max over H∞ constraints and points of max_k σ̄(W T) on the design grid
  double min_gamma = std::numeric_limits<double>::quiet_NaN();  ///< when infeasible
  int solver_iterations = 0;
  double time_s = 0;
  bool accepted = false;             ///< the controller replaced the previous best
  /// The solver stalled (solver_status numerical_trouble / iteration_limit) with relative gap ≤ 1e-3
  /// at a point whose LMIs were verified to hold; its controller was used.
  bool near_optimal = false;
  double solver_gap = 0;             ///< the solver's final relative duality gap
  /// grid.certify: re-solves of this step after measured samples were added (solver_iterations,
  /// time_s and convex_bound include them; solver_status and solver_gap are the last solve's).
  int certify_rounds = 0;
  int added_samples = 0;             ///< measured frequencies those rounds added to the stage's H∞ constraints
  /// grid.certify: max over H∞ constraints, points and measured samples of σ̄(W T) of the step's
  /// controller (NaN when not evaluated).
  double hinf_measured = std::numeric_limits<double>::quiet_NaN();
};

/// The certification of the H∞ constraints on the measured grid (GridSpec::certify) of the kept
/// feedback controller and feedforward.
struct CertificationReport {
  bool enabled = false;
  bool certified = false;            ///< every H∞ constraint ≤ 1 + tolerance at every measured sample and point
  double tolerance = 0;
  double worst_ratio = std::numeric_limits<double>::quiet_NaN();  ///< max of σ̄(W T) over both stages' H∞ constraints
  std::string stage, point, channel; ///< where worst_ratio is ("feedback"/"feedforward", point name, canonical channel)
  double frequency_rad_s = std::numeric_limits<double>::quiet_NaN();
  int rounds = 0;                    ///< re-solves over all steps
  VectorXd added_frequencies;        ///< rad/s, ascending: measured samples added to either stage's H∞ constraints
  /// rad/s, in the order added: those of the feedback stage (a design warm-started from this
  /// result, DesignOptions::warm, starts with them, so that the solver state fits its problem)
  VectorXd feedback_added;
};

/// Singular values of one weighted-channel on one grid at one point.
struct ChannelResponse {
  std::string channel;               ///< canonical name, "stacked" for a block objective
  Norm norm = Norm::H2;
  VectorXd frequencies;              ///< rad/s
  /// nf × min(rows, cols) of T, descending: unweighted for a channel with a scalar weight, else of
  /// the weighted (stacked) matrix W_L T W_R (then bound = 1)
  MatrixXd singular_values;
  VectorXd bound;                    ///< 1/|W(e^{jω Ts})|: H∞ constraint bound on σ̄(T)
  double peak_ratio = 0;             ///< max_k σ̄(W T) (H∞: must be ≤ 1)
  double peak_frequency = 0;         ///< rad/s
};

struct PointReport {
  std::string name;
  double scheduling_value = 0, sigma = 0;
  StateSpace controller;             ///< minimal realisation of K(σ_p)
  std::optional<StateSpace> feedforward;  ///< minimal realisation of F(σ_p)
  bool stable = false;               ///< generalized Nyquist on the check grid
  int closed_loop_unstable = 0;
  std::vector<Margins> margins;      ///< loop-at-a-time, per channel
  double max_sensitivity = 0, max_complementary = 0;
  std::vector<ChannelResponse> design_grid, check_grid;
};

/// Balanced truncation of K(σ_p) (integrators/unstable part kept apart), before vs after.
struct ReductionReport {
  std::string point;
  int order_before = 0, order_after = 0;
  double error_bound = 0;
  double objective_before = 0, objective_after = 0;   ///< this point's H2 objective (check grid)
  double hinf_before = 0, hinf_after = 0;             ///< worst H∞ ratio (check grid)
  double min_phase_margin_before = 0, min_phase_margin_after = 0;  ///< deg
  bool stable_after = false;
};

struct DesignResult {
  static constexpr const char* kSchema = "fdtune.design/1";
  DesignStatus status = DesignStatus::SolverFailure;
  std::string message;
  double min_gamma = std::numeric_limits<double>::quiet_NaN();  ///< smallest γ found when infeasible
  LpvFactors feedback;               ///< K = X Y⁻¹ (empty matrices if no step succeeded)
  std::optional<LpvFactors> feedforward;  ///< F = N D⁻¹
  int preview_horizon = 0;
  StateSpace initial_controller;     ///< K_c (PID or given)
  double initial_objective = 0;      ///< objective of the fitted K_c
  double first_step_solver_objective = std::numeric_limits<double>::quiet_NaN();  ///< raw optimum of step 1 (the units of the problem given to DesignOptions::first_step; solved to the final tolerances when that is set, else to the intermediate ones if more steps follow)
  double objective = 0;              ///< best feedback objective (minimize "hinf": its gamma)
  /// minimize "hinf": the common bound γ of the best controller, max over the H∞ entries, points
  /// and design samples of σ̄(W T) (the constraints hold with weights W/γ); NaN otherwise.
  double gamma = std::numeric_limits<double>::quiet_NaN();
  double feedforward_objective = 0;
  std::vector<StepRecord> history;
  VectorXd design_frequencies, check_frequencies;  ///< rad/s
  std::vector<PointReport> points;
  std::vector<ReductionReport> reduction;
  double worst_hinf_check = 0;       ///< max over points/constraints of σ̄(W T) on the check grid
  std::string worst_hinf_where;      ///< "point/channel at ω rad/s"
  CertificationReport certification;
  double total_time_s = 0;
  /// Warm-start data: last accepted feedback parameters and solver state.
  VectorXd feedback_params;
  sdp::Result feedback_solver;
};

/// Progress of a design, reported at the start of a stage, after every solver iteration and when
/// a convex step finishes (the pointers are valid during the callback only).
struct DesignProgress {
  std::string stage;                 ///< "pid", "fit", "feedback", "feedforward", "analysis"
  int step = 0, max_steps = 0;       ///< 1-based convex step within the stage and the stage's maximum (0 outside the steps)
  const sdp::IterationInfo* solver = nullptr;  ///< the solver iteration just done, else null
  const StepRecord* finished = nullptr;        ///< the step just finished (its history record), else null
  double best_objective = 0;         ///< the stage's best objective so far (inf before its first accepted step)
  int round = 0;                     ///< the step's certification re-solve (grid.certify; 0: its first solve)
};

struct DesignOptions {
  std::function<void(const DesignProgress&)> progress;
  /// Polled by the solver within every iteration and between steps: once set, the design stops
  /// with status Cancelled (keeping the steps that finished).
  const std::atomic<bool>* cancel = nullptr;
  /// Overrides spec.max_iterations when > 0 (the CLI's --iterations).
  int max_iterations = 0;
  /// Start from a previous result of the same spec structure (same grid, orders, objectives
  /// count): its feedback controller is K_c and its solver state the warm start; with
  /// grid.certify its feedback stage's added samples (CertificationReport::feedback_added) are in
  /// the first step's problem from the start.
  const DesignResult* warm = nullptr;
  /// If set, called with the first feedback convex step before it is solved (e.g. to export it:
  /// sdpa_text in export.h); that step is then solved to the final tolerances, so that its optimum
  /// (DesignResult::first_step_solver_objective) compares with other solvers'.
  std::function<void(const sdp::FrequencyLmiProblem&)> first_step;
  bool analyse = true;               ///< per-point reports (skip for timing loops)
};

/// Runs the whole design. Bad spec/data combinations (missing scheduling variable, dimension
/// mismatches) throw std::invalid_argument naming the field; numerical outcomes are in the status.
DesignResult design(const FrequencyResponseSet& frf, const DesignSpec& spec, const DesignOptions& options = {});

/// The design indices chosen on the measured grid (Remark 3: log targets + resonance neighbourhoods).
std::vector<int> design_grid_indices(const FrequencyResponseSet& frf, const GridSpec& grid);

}  // namespace fdtune::synthesis
