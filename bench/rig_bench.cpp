// Benchmark: real-time factor of the simulated cylindrical arm with its three motor
// drivers and the 1 kHz outer loop (goal ≥ 20× faster than real time on one core) with the compiled
// dynamics and fixed-step RK4 (the CLI default), side by side with the Simbody model at the same
// RK4 step and with Simbody's error-controlled integrator (the baseline), and the wall time of the
// paper's 15-point multisine campaign with the default path. Build in Release: scripts/bench.sh rig  (optional argument: "rtf" or "campaign").
#include "malloc_setup.h"
#include "fdtune/models/control_loop.h"
#include "fdtune/models/experiment.h"
#include "fdtune/models/hilbert_reference.h"
#include "fdtune/models/workflows.h"

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

namespace {

using namespace fdtune::models;
using Clock = std::chrono::steady_clock;

double load_average() {
  std::ifstream f("/proc/loadavg");
  double l = -1;
  f >> l;
  return l;
}

const std::string kModel = std::string(FDTUNE_SOURCE_DIR) + "/models/cylindrical_arm.json";

enum class Path { CompiledRK4, SimbodyRK4, SimbodyRKM };

CylindricalRigOptions options(const CylindricalArmParameters& p, Path path) {
  CylindricalRigOptions o;
  o.gains = default_driver_gains(p);
  if (path != Path::SimbodyRKM) o.simulation.fixed_step = o.outer_sample_time / o.driver_ticks_per_sample;
  if (path == Path::CompiledRK4) o.simulation.dynamics = CylindricalArmSimulation::Dynamics::Compiled;
  return o;
}

// Open-loop Hilbert tracking (the arm moving through the volume, drivers active): seconds of
// simulated time per second of wall time, best of `repeats`.
double real_time_factor(const CylindricalArmParameters& p, Path path, double seconds, int repeats) {
  HilbertReferenceOptions ho;
  const HilbertReference ref = hilbert_reference(ho);
  const Eigen::Index n = static_cast<Eigen::Index>(seconds / 1e-3);
  double best = 1e300;
  for (int r = 0; r < repeats; ++r) {
    CylindricalRig rig(p, options(p, path));
    OpenLoopController ol;
    const auto t0 = Clock::now();
    const TrackingRun run = run_tracking(rig, ol, ref.cylindrical.topRows(n));
    best = std::min(best, std::chrono::duration<double>(Clock::now() - t0).count());
    if (run.y.rows() != n) std::abort();
  }
  return seconds / best;
}

}  // namespace

int main(int argc, char** argv) {
  fdtune::configure_malloc(argv);
  const std::string what = argc > 1 ? argv[1] : "all";
  const CylindricalArmParameters p = load_cylindrical_arm(kModel);
  std::printf("load average at start: %.2f (2 cores)\n", load_average());
  if (what == "all" || what == "rtf") {
    const double compiled = real_time_factor(p, Path::CompiledRK4, 20.0, 3);
    const double simbody = real_time_factor(p, Path::SimbodyRK4, 10.0, 1);
    const double adaptive = real_time_factor(p, Path::SimbodyRKM, 5.0, 1);
    std::printf("\n| dynamics + integrator | simulated | real-time factor | goal |\n|---|---|---|---|\n");
    std::printf("| compiled (Eigen) + fixed-step RK4, 1 step per 0.25 ms driver tick (fdtune default) | 20 s Hilbert, best of 3 | %.1fx | >= 20x: %s |\n",
                compiled, compiled >= 20 ? "met" : "NOT met");
    std::printf("| Simbody + fixed-step RK4, same step | 10 s Hilbert | %.1fx | |\n", simbody);
    std::printf("| Simbody + error-controlled RKM 1e-8, restart per tick (baseline) | 5 s Hilbert | %.1fx | |\n", adaptive);
    std::printf("speed-up of the default over Simbody RK4: %.1fx, over the baseline: %.1fx\n", compiled / simbody,
                compiled / adaptive);
  }
  if (what == "all" || what == "campaign") {
    CylindricalRigPlant plant(p, options(p, Path::CompiledRK4));
    MultisineExperimentOptions ms = campaign_multisine();
    ms.max_bin = 400;
    const std::vector<CampaignPoint> grid = default_cylindrical_grid(p.l1);
    const auto t0 = Clock::now();
    const fdtune::FrequencyResponseSet set = measure_campaign(plant, grid, ms, rig_inputs(), rig_outputs());
    const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
    const double simulated = static_cast<double>(grid.size()) * 3 * static_cast<double>(ms.realisations) *
                             static_cast<double>(ms.transient_periods + ms.periods) * static_cast<double>(ms.period_samples) * 1e-3;
    std::printf("\n| campaign | experiments | simulated | wall | real-time factor |\n|---|---|---|---|---|\n");
    std::printf("| 15 points (paper grid), compiled RK4, 3 inputs x 2 realisations x (1+2) periods of 1 s, %zu frequencies | %zu | %.0f s | %.1f s | %.1fx |\n",
                static_cast<std::size_t>(set.frequencies.size()), grid.size() * 3 * 2, simulated, wall, simulated / wall);
  }
  std::printf("load average at end: %.2f\n", load_average());
  return 0;
}
