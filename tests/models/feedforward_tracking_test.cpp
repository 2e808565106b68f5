// The designed feedforward helps: on the simulated arm, the LPV 2DoF controller of the example spec
// (models/examples/arm_design_spec_lpv.json), designed on the FRFs of the 15-point {r, h} grid
// measured with the kinematic compensation in place, tracks a piece of the Hilbert curve with a
// smaller deviation than the same K(σ) with F = I.
#include "fdtune/engine/codecs.h"
#include "fdtune/engine/lti.h"
#include "fdtune/engine/synthesis/spec.h"
#include "fdtune/models/hilbert_reference.h"
#include "fdtune/models/workflows.h"

#include <gtest/gtest.h>

#include <string>

namespace fdtune::models {
namespace {

const std::string kSource = FDTUNE_SOURCE_DIR;

TEST(Feedforward, DesignedFTracksAPieceOfTheHilbertCurveBetterThanIdentity) {
  const CylindricalArmParameters p = load_cylindrical_arm(kSource + "/models/cylindrical_arm.json");
  CylindricalRigPlant plant(p, standard_rig_options(p));
  calibrate_and_compensate(plant.rig());
  const std::vector<CampaignPoint> points = default_cylindrical_grid(p.l1);
  const FrequencyResponseSet frf = measure_campaign(plant, points, campaign_multisine(), rig_inputs(), rig_outputs());

  const std::string spec_path = kSource + "/models/examples/arm_design_spec_lpv.json";
  synthesis::DesignSpec spec = synthesis::parse_design_spec(parse_json(read_file(spec_path), spec_path), frf.sample_time);
  synthesis::DesignOptions options;
  options.analyse = false;
  const synthesis::DesignResult d = synthesis::design(frf, spec, options);
  ASSERT_TRUE(d.status == synthesis::DesignStatus::Converged || d.status == synthesis::DesignStatus::IterationLimit) << d.message;
  ASSERT_TRUE(d.feedforward.has_value()) << d.message;
  for (double sigma : {-1.0, 0.0, 1.0}) {  // the spec's F(1) = I, for every σ
    const MatrixXcd f1 = evaluate(d.feedforward->quotient(sigma), cd(1, 0));
    EXPECT_LT((f1 - MatrixXcd::Identity(3, 3)).norm(), 1e-6) << "σ " << sigma;
  }

  // The first 8 segments of the curve (about 12 s), the same reference for both runs.
  const HilbertReference ref = hilbert_reference(HilbertReferenceOptions{});
  const Eigen::MatrixXd piece = ref.cylindrical.topRows(12000);
  const auto with_f = lpv_controller(d.feedback, d.feedforward, d.preview_horizon);
  const auto with_identity = lpv_controller(d.feedback, std::nullopt, 0);
  const Eigen::Index settle = 500;  // 0.5 s at the start pose, unrecorded
  const TrackingRun a = run_tracking(plant.rig(), *with_f, piece, {}, nullptr, settle);
  const TrackingRun b = run_tracking(plant.rig(), *with_identity, piece, {}, nullptr, settle);
  EXPECT_FALSE(a.saturated);
  EXPECT_FALSE(b.saturated);
  ASSERT_TRUE(std::isfinite(a.l2) && std::isfinite(b.l2));
  std::cout << "delta L2: designed F " << a.l2 << " m (RMS " << a.rms * 1e3 << " mm), F = I " << b.l2 << " m (RMS " << b.rms * 1e3
            << " mm)\n";
  EXPECT_LT(a.l2, 0.95 * b.l2);
}

}  // namespace
}  // namespace fdtune::models
