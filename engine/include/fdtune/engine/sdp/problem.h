#pragma once
// Generic block-angular SDP in SDPA's convention:
//   minimise c^T x  subject to  Σ_i x_i F_i^{(j)} − F_0^{(j)} ⪰ 0  for every block j,
// with real symmetric (or diagonal) blocks. Variables occurring in exactly one block are treated
// as local to it and eliminated per block; the rest are shared.

#include "fdtune/engine/sdp/solver.h"

#include <Eigen/Dense>

#include <vector>

namespace fdtune::sdp {

/// One nonzero of a constraint matrix (upper or lower triangle, stored once; 0-based).
struct Entry {
  int matrix;  ///< 0 = F_0, i = F_i (1-based variable index, as in SDPA)
  int block;   ///< 0-based block index
  int row, col;
  double value;
};

struct SdpaProblem {
  int num_variables = 0;          ///< m
  std::vector<int> block_sizes;   ///< SDPA block structure: n > 0 dense, n < 0 diagonal of |n|
  Eigen::VectorXd c;              ///< objective, length m
  std::vector<Entry> entries;     ///< all nonzeros, symmetric entries stored once
  double objective_offset = 0;    ///< added to reported objectives (not part of the file format)
};

/// Throws std::invalid_argument naming the field if sizes, indices or values are invalid
/// (index out of range, non-finite value, inconsistent diagonal-block entry).
void validate(const SdpaProblem& problem);

/// Solves the SDP with the interior-point core in generic block-angular mode.
Result solve(const SdpaProblem& problem, const Options& options = {}, const WarmStart* warm = nullptr);

/// Smallest eigenvalue of block j of Σ_i x_i F_i − F_0 (for feasibility checks).
std::vector<double> block_min_eigenvalues(const SdpaProblem& problem, const Eigen::VectorXd& x);

}  // namespace fdtune::sdp
