#pragma once
// Internal: the certification of a convex step's H∞ constraints on the measured grid
// (GridSpec::certify; design.cpp runs the rounds). The LMI of an H∞ constraint is an inner
// approximation at each design sample, so σ̄(W T) ≤ 1 holds there up to the solver's accuracy;
// between design samples it may not. Every measured sample of every point is evaluated with the
// convex step's own channel evaluation (convex_step.h: evaluate), and the samples where a bound
// is exceeded are added, H∞ constraints only, to the stage's samples for the next solve.
#include "convex_step.h"

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/sdp/frequency_lmi.h"

#include <functional>
#include <string>
#include <vector>

namespace fdtune::synthesis::detail {

/// Measured samples added on each side of a violating one: a guard against the re-solved
/// controller moving a peak of σ̄(W T) onto the adjacent measured sample, which would then need a
/// round of its own. Measured (certify_test.cpp): the 9-point family took 3 rounds with 0 and 1
/// neighbours (6 and 7 samples added), a 20-point log grid's first step 2 rounds with 0, 1 and 2
/// (65, 80, 90 samples): one costs a few samples and no rounds there; more only add samples.
constexpr int kCertifyNeighbours = 1;

/// One stage's data on the whole measured grid: every measured sample of every operating point
/// as an H∞-only sample with the stage's weights, the stage parametrisation's coordinates at them,
/// S there (feedforward), and which measured samples the stage's problem already has.
struct MeasuredStage {
  std::vector<PointData> pts;
  Coordinates coords;
  std::vector<std::vector<MatrixXcd>> S;  ///< feedforward: S = Y Φ⁻¹ of the final feedback [point][sample]
  StageData stage;                         ///< objectives, feedforward, preview (its coords and S: the members above)
  VectorXd frequencies;                    ///< rad/s, the measured grid
  std::vector<bool> in_problem;            ///< per measured sample: a sample of the stage's problem
  std::vector<int> added;                  ///< measured samples added so far, in the order added
};

/// Sets a measured sample's objective data (Sample::ch for the feedback objectives, Sample::W
/// for the feedforward ones) at point p and measured sample i; z and P are already set.
using SampleFill = std::function<void(size_t p, Eigen::Index i, Sample& s)>;

/// Sample::W of `objectives`' scalar weights on the measured grid (the feedforward stage's fill).
SampleFill scalar_weights_fill(const std::vector<Objective>& objectives, const VectorXd& frequencies_rad_s);

/// The measured stage of `objectives` (their data on the measured grid set by `fill`) for the
/// points of `design_pts` (names, σ) and the parametrisation `par`; `design_indices` are the
/// measured samples of the design grid. The caller sets S (feedforward) and stage.feedforward/preview.
MeasuredStage measured_stage(const FrequencyResponseSet& frf, const std::vector<PointData>& design_pts, const std::vector<int>& design_indices,
                             const std::vector<Objective>& objectives, const Parametrization& par, const SampleFill& fill, int threads);

/// S = Y Φ⁻¹ (Φ = Y + P X) of the feedback parameters x at every sample of every point.
std::vector<std::vector<MatrixXcd>> sensitivities(const Parametrization& par, const VectorXd& x, const std::vector<PointData>& pts,
                                                  const Coordinates& coords, int threads);

/// A controller's worst H∞ ratio on the measured grid and the samples that exceed the bound.
struct CertifyCheck {
  double worst = 0;                  ///< max over points, H∞ objectives and measured samples of σ̄(W T)
  int point = -1, sample = -1, objective = -1;  ///< where (sample: measured index; −1 if no H∞ objective)
  std::vector<int> violating;        ///< measured samples (ascending) with σ̄(W T) > 1 + tolerance at some point
  std::string stop;                  ///< why the certification rounds stopped before the check passed (empty: rounds used up, or passed)
  bool certified() const { return violating.empty(); }
};

CertifyCheck check_measured(const Parametrization& par, const VectorXd& x, const MeasuredStage& m, double tolerance, int threads);

/// The violating samples and their kCertifyNeighbours neighbours that the problem does not have yet
/// (ascending).
std::vector<int> samples_to_add(const CertifyCheck& check, const MeasuredStage& m);

/// Appends the measured samples `idx` to every point's samples of the stage's problem (`pts`, its
/// coordinates and, feedforward, its S) and marks them in m.
void add_samples(MeasuredStage& m, const std::vector<int>& idx, std::vector<PointData>& pts, Coordinates& coords,
                 std::vector<std::vector<MatrixXcd>>* S);

/// Warm-start locals of a solve of `now` from a result of `before`, whose points had the first
/// samples of `now`'s: the old blocks' locals in place and none for the appended H∞ blocks.
std::vector<VectorXd> extend_locals(const sdp::FrequencyLmiProblem& before, const std::vector<VectorXd>& locals,
                                    const sdp::FrequencyLmiProblem& now);

}  // namespace fdtune::synthesis::detail
