#pragma once
// Exports of a design: the 2DoF LPV controller as a C header with a fixed-step update (no
// allocation, LPV evaluation from the scheduling value), the engine's reference simulation of the
// same law, and a convex step in SDPA sparse form (DesignOptions::first_step).
//
// The deployed law per sample t (N_a = preview horizon, r_ahead(t) = reference N_a samples ahead):
//   r(t) = r_ahead(t − N_a) (zero before the start),  e = r(t) − y(t),
//   u = K(σ) e + F(σ) r_ahead,   σ = (value − center)/half_range,
// with K = X Y⁻¹ and F = N D⁻¹ in the eq.-29 form: v = D2⁻¹(e − C_Y(σ) x), u_K = C_X(σ) x + D1 v,
// x⁺ = A x + B v.

#include "fdtune/engine/synthesis/design.h"

#include <string>

namespace fdtune::sdp {
struct FrequencyLmiProblem;
}  // namespace fdtune::sdp

namespace fdtune::synthesis {

/// C99 header text. `prefix` names everything (`<prefix>_state`, `<prefix>_init`, `<prefix>_step`);
/// must be a C identifier. Throws std::invalid_argument if the result has no feedback controller.
std::string c_header(const DesignResult& result, const std::string& prefix = "fdtune_ctrl");

/// Reference simulation with the eq.-29 state-space matrices at each σ(t) (Eigen, not the header's
/// code path). values: T scheduling values; r_ahead, y: T × ny. Returns u: T × nu.
MatrixXd simulate_deployed(const DesignResult& result, const VectorXd& values, const MatrixXd& r_ahead, const MatrixXd& y);

/// SDPA sparse text of a convex step (sdp::to_sdpa: the equalities eliminated), with `comment`
/// as its header line; the file's objective offset and parameters are those of sdp::SdpaExport.
std::string sdpa_text(const sdp::FrequencyLmiProblem& step, const std::string& comment = "fdtune design: first feedback convex step");

}  // namespace fdtune::synthesis
