#pragma once
// A known parametric plant family for tests and benchmarks of the synthesis (fdtune::testing;
// generalises the plant of synthetic.h to state space): per output a first-order low-pass static part plus three
// lightly damped resonances whose frequencies shift with σ ∈ [−1, 1] (ω_m(σ) = ω_m0 (1 + 0.2 σ)),
// coupled through seeded random directions; ZOH-discretised at the sample time.

#include "fdtune/engine/frequency_response.h"
#include "fdtune/engine/lti.h"

#include <string>
#include <vector>

namespace fdtune::synthesis {

struct PlantFamilyOptions {
  int outputs = 3;
  double sample_time = 1e-3;     ///< s
  double damping = 0.03;
  unsigned seed = 1234;
  std::string variable = "r";    ///< scheduling name; value r = 0.35 + 0.2 σ
};

/// Discrete plant at σ (ny = nu = outputs, 2 + 6·outputs... states).
StateSpace plant_at(const PlantFamilyOptions& options, double sigma);
/// Scheduling value ↔ σ of the family.
inline double family_value(double sigma) { return 0.35 + 0.2 * sigma; }
/// FRF set at the given σ values on a log grid of `frequencies` points in [2π·0.5, π/Ts] rad/s.
FrequencyResponseSet plant_family_frf(const PlantFamilyOptions& options, const std::vector<double>& sigmas, int frequencies);

}  // namespace fdtune::synthesis
