#pragma once
// Test helper: SDPA instances of the robotic-arm LMIs (H2 and H∞ blocks of the synthetic plant
// family, LPV controller of order 3 × chain_order, integral action) exported without the
// congruence scaling the design applies: the badly scaled input a generic solver may be given.

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "fdtune/engine/sdp/sdpa_format.h"
#include "fdtune/testing/synthetic.h"

#include <string>

namespace fdtune::test {

struct UnscaledInstance {
  sdp::SyntheticInstance structured;  ///< the structured problem (FrequencyLmiProblem)
  sdp::SdpaExport sdpa;               ///< its exact SDPA form
};

inline UnscaledInstance unscaled_arm_instance(int points, int frequencies, int chain_order = 6) {
  sdp::SyntheticOptions o;
  o.outputs = 3;
  o.points = points;
  o.frequencies = frequencies;
  o.chain_order = chain_order;
  o.lpv = true;
  o.h2 = o.hinf = true;
  o.integral_action = true;
  o.scale_blocks = false;
  UnscaledInstance inst{sdp::make_synthetic_instance(o), {}};
  inst.sdpa = sdp::to_sdpa(inst.structured.problem);
  return inst;
}

/// Writes the instance's SDPA file (with its objective offset in a comment) and returns the path.
inline std::string write_unscaled_arm_instance(const UnscaledInstance& inst, const std::string& path) {
  sdp::write_sdpa_file(path, inst.sdpa.sdpa, "robotic-arm LMIs, synthetic plant family, not congruence-scaled");
  return path;
}

}  // namespace fdtune::test
