#pragma once
// Internal: a FrequencyLmiProblem built for the interior-point core — its blocks, maps, batched
// kernels and the fused Newton assembly (built in frequency_lmi.cpp), shared by the solve and
// the SDPA export.

#include "fdtune/engine/sdp/frequency_lmi.h"
#include "frequency_batch.h"
#include "frequency_block.h"
#include "frequency_kernels.h"
#include "frequency_map.h"
#include "ipm_core.h"

#include <Eigen/Dense>

#include <map>
#include <memory>
#include <utility>
#include <vector>

namespace fdtune::sdp::detail {

/// The problem as the core sees it (CoreProblem) and what it refers to.
struct Built {
  std::unique_ptr<FrequencyMap> map;
  std::unique_ptr<NullSpaceMap> reduced;
  std::vector<std::unique_ptr<FrequencyBlock>> blocks;
  std::vector<cd> f0;  ///< the blocks' constant terms, one allocation
  std::map<std::pair<int, int>, std::unique_ptr<const batch::Extras>> extras;  ///< per (kind, nz), shared by the blocks
  std::unique_ptr<FrequencyKernels> kernels;
  /// The fused Newton assembly's batches: per chunk of the map, per 8 frequencies, one lane set
  /// per operating point of the chunk's class, and their shape code.
  struct FusedBatch {
    int k0 = 0, code = 0;
    std::vector<FrequencyKernels::LaneSet> sets;
  };
  std::vector<std::vector<FusedBatch>> fused;
  mutable std::vector<double> partials, partials_rhs;  ///< the fused pass's adjoint partials (FrequencyMap::partial_offset)
  mutable std::vector<double> lifted;                  ///< its forward's T_pb (FrequencyMap::lift_params)
  std::vector<double> lifted_dx;                       ///< the direction's T_pb (CoreProblem::forward_direction)
  detail::CoreProblem<cd> core;
  Eigen::MatrixXd N;
  Eigen::VectorXd xp, c_theta;
};

/// Builds B from p (validated): blocks, maps, the null space of the equalities; with batched, the
/// batched kernels (their constant data in kernel_data when given) and the fused assembly.
void build(const FrequencyLmiProblem& p, Built& B, bool batched = false, int threads = 1,
           LaneBuffer* kernel_data = nullptr);

}  // namespace fdtune::sdp::detail
