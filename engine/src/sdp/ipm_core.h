#pragma once
// Internal: the interior-point core shared by the generic and the structured modes.
// Blocks see the shared variables x only through their group's coordinates u_g = P_g x (+ offset);
// a CoordinateMap implements P, P^T and Σ P_g^T H_g P_g. See docs/SOLVER.md.

#include "fdtune/engine/sdp/solver.h"

#include "../parallel.h"
#include "lane_buffer.h"

#include <Eigen/Dense>

#include <array>
#include <complex>
#include <cstddef>
#include <functional>
#include <vector>

namespace fdtune::sdp::detail {

template <typename Scalar>
using Mat = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;

/// dst -= a b without aliasing. Small operands (the per-block work: every dimension ≤ 40) use
/// Eigen's coefficient-based product, which skips the GEMM kernel's packing and blocking; larger
/// ones use GEMM.
inline bool small_product(Eigen::Index m, Eigen::Index k, Eigen::Index n) { return m <= 40 && k <= 40 && n <= 40; }
template <typename D, typename A, typename B>
void mul_sub(D&& dst, const A& a, const B& b) {
  if (small_product(a.rows(), a.cols(), b.cols())) dst.noalias() -= a.lazyProduct(b);
  else dst.noalias() -= a * b;
}

using fdtune::detail::parallel_for;

/// One Hermitian LMI F(u, l) = F0 + Σ_t u_t E_t + Σ_s l_s G_s ⪰ 0 in its group coordinates u
/// and its own local variables l.
template <typename Scalar>
class Block {
 public:
  virtual ~Block() = default;
  virtual int size() const = 0;
  virtual int num_local() const = 0;
  virtual const Eigen::VectorXd& local_cost() const = 0;
  /// F(u, l) (u includes the map's offset).
  virtual void value(const Eigen::VectorXd& u, const Eigen::VectorXd& l, Mat<Scalar>& F) const = 0;
  /// Linear part: Σ du_t E_t + Σ dl_s G_s.
  virtual void apply(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Mat<Scalar>& dF) const = 0;
  /// gu_t += Re tr(E_t W); gl_s = Re tr(G_s W).
  virtual void adjoint(const Mat<Scalar>& W, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const = 0;
  /// HKM Schur pieces H(a, b) = Re tr(E_a S^-1 E_b Z): Huu += uu part, Hul = ul part, Hll = ll part.
  virtual void schur(const Mat<Scalar>& Sinv, const Mat<Scalar>& Z, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
                     Eigen::MatrixXd& Hll) const = 0;
};

/// x ↦ (u_g)_g and its adjoints.
class CoordinateMap {
 public:
  virtual ~CoordinateMap() = default;
  virtual int num_shared() const = 0;
  virtual int num_groups() const = 0;
  virtual int group_dim(int g) const = 0;
  /// u_g = P_g x (+ offset_g if with_offset).
  virtual void forward(const Eigen::VectorXd& x, bool with_offset, std::vector<Eigen::VectorXd>& u,
                       int threads) const = 0;
  /// g = Σ_g P_g^T gu_g.
  virtual void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int threads) const = 0;
  /// H = Σ_g P_g^T Hu_g P_g (only the lower triangle of each Hu_g need be valid; H full).
  virtual void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int threads) const = 0;
};

template <typename Scalar>
class BatchKernels;
template <typename Scalar>
struct Workspace;

/// The residual pass run inside a fused Newton assembly (CoreProblem::assemble). The pass forms
/// the groups' coordinates, 𝒜*(Z) and the predictor's right-hand side in lanes, without
/// Workspace::u, gu and rg.
struct FusedResidual {
  const double* step = nullptr;       ///< the last iteration's (α_p, α_d) to apply first, or null
  std::vector<char>* ok = nullptr;    ///< per block: 0 where the Cholesky of S or Z failed
  std::vector<char>* done = nullptr;  ///< per batch (CoreProblem::batch_starts): set to 1 when done
  Eigen::VectorXd* gradient = nullptr;  ///< out: the shared part of 𝒜*(Z) (map->adjoint of the groups' parts)
  /// out: the shared part of the predictor's 𝒜*(W) with the local elimination (what map->adjoint
  /// of Workspace::rg would give).
  Eigen::VectorXd* predictor_rhs = nullptr;
  const Eigen::VectorXd* x = nullptr;  ///< the shared variables (the groups' coordinates: map->forward with offset)
};

template <typename Scalar>
struct CoreProblem {
  const CoordinateMap* map = nullptr;
  const BatchKernels<Scalar>* batch = nullptr;  ///< optional batched per-block work
  Eigen::VectorXd c;                          ///< cost of the shared variables
  double offset = 0;                          ///< added to both objectives
  std::vector<const Block<Scalar>*> blocks;   ///< ordered by group
  std::vector<std::vector<int>> group_blocks; ///< blocks of each group
  /// The first group of each batch (increasing from 0, at most BatchKernels::kBatch groups per
  /// batch; the batches the kernels are called with). Empty: every kBatch groups.
  std::vector<int> batch_starts;
  /// Optional fused Newton assembly: the batched Schur pieces and M = Σ_g P_g^T H_g P_g in one
  /// pass, without the group matrices ws.Hg (hll_ok[j] = 0 where H_ll is not positive definite;
  /// poll() false = cancelled), and the predictor's first half (BatchKernels::direction_rhs
  /// with predictor, into ws.rg); with norms, the start rule's pass (BatchKernels::norms) the
  /// same way. When set, it covers every group and ws.Hg stays unsized; otherwise the core runs
  /// the schur (norms) pass and CoordinateMap::hessian.
  /// With `residual` (not with norms): each batch's residual pass (BatchKernels::residual with
  /// residual->step, its Cholesky failures into residual->ok) runs in the same pass, right before
  /// that batch's Schur pieces, which then read S^-1 and Z while they are in cache;
  /// residual->done[batch] = 1 for each batch it has done.
  std::function<void(Workspace<Scalar>& ws, std::vector<char>& hll_ok, Eigen::MatrixXd& M, int threads,
                     const std::function<bool()>& poll, bool norms, const FusedResidual* residual)>
      assemble;
  /// Optional: takes the place of map->forward(dx, false, Workspace::du) for the direction's back
  /// substitution, when the batched kernels form their groups' du from dx themselves (every
  /// group batched; Workspace::du is then not written).
  std::function<void(const Eigen::VectorXd& dx)> forward_direction;
  /// Optional, with forward_direction: the corrector's shared right-hand side (what map->adjoint
  /// of Workspace::rg gives after the corrector's direction_rhs with `target`), from the lanes
  /// the predictor's back substitution kept (Workspace::rg, rs are then not written).
  std::function<void(double target, Eigen::VectorXd& rhs, int threads)> corrector_rhs;
};

/// Reusable storage (keep one across solves of the same size to avoid reallocation).
template <typename Scalar>
struct Workspace {
  struct PerBlock {
    Mat<Scalar> S, Z, Sinv, F0, Rp, dS, dZ, dSa, dZa, W;
    Eigen::VectorXd l, dl, rdl, gl, rl, yl, gs;  // gs: 𝒜_l*(S^-1) (batched corrector, see direction_back)
    Eigen::MatrixXd Hul, Hll, HllL, HllInvHlu;  // HllL: lower Cholesky factor of Hll
    Mat<Scalar> kept_dS, kept_dZ;  // the direction before a centrality correction (its undo)
    Eigen::VectorXd kept_dl;
  };
  enum Sum { kCost, kF0Z, kRp, kRdl, kGl, kSZ };  ///< d·l, tr(F0 Z), ‖Rp‖², ‖rdl‖², ‖gl‖², tr(S Z)
  std::vector<PerBlock> blocks;
  /// Per block: the residual pass's scalars (indexed by Sum) and the predictor's trace products
  /// tr(S dZ), tr(dS Z), tr(dS dZ) (real parts), summed by the core in block order. Contiguous,
  /// not in PerBlock (~650 bytes apart there: every pass then wrote, and the core's serial sums
  /// read, one cache line per block).
  std::vector<std::array<double, 6>> sums;
  std::vector<std::array<double, 3>> aff;
  /// Per block, from a norms pass of the batched kernels: max_s sqrt(H_ll(s, s)) and
  /// max_s (1 + |c_s|) / (1 + sqrt(H_ll(s, s))) over its local directions s (0 and 0 without
  /// any; -1: not set, then the core reads blocks[j].Hll).
  std::vector<std::array<double, 2>> local_norms;
  std::vector<Eigen::VectorXd> u, du, gu, rg, rs;  // rs: the batched corrector's target part of rg
  std::vector<Eigen::MatrixXd> Hg;
  Eigen::MatrixXd M;
  Eigen::LLT<Eigen::MatrixXd> M_llt;
  Eigen::VectorXd x, dx, rd, rhs, grad;
  Eigen::VectorXd rhs_fused;  ///< the predictor's adjoint formed by a fused assembly (FusedResidual::predictor_rhs)
  /// The iteration state of the blocks that BatchKernels::stored says live in it (their
  /// matrices and local vectors in `blocks` stay empty).
  LaneBuffer lanes;
  /// The stored blocks' direction before a centrality correction (BatchKernels::keep_direction).
  std::vector<double> kept_direction;
  /// The batched kernels' constant data (K, F0, local costs in lanes), kept here between solves
  /// so that a design's steps refill the same pages instead of faulting in fresh ones.
  LaneBuffer kernel_data;
};

/// Batched per-block work over kBatch consecutive groups of the same structure (SIMD across
/// groups). A call returns false when its groups cannot be batched; the core then does them
/// block by block, with the same formulas.
template <typename Scalar>
class BatchKernels {
 public:
  static constexpr int kBatch = 8;
  virtual ~BatchKernels() = default;
  /// Whether block j keeps its iteration state in ws.lanes (a structure-of-arrays layout the
  /// kernels read and write in place) rather than in ws.blocks[j]. The core reaches such a
  /// block's state only through read/write below.
  virtual bool stored(int /*j*/) const { return false; }
  /// Sizes ws.lanes for this problem (called once per solve before any other call).
  virtual void prepare(Workspace<Scalar>& /*ws*/) const {}
  /// The matrices of a stored block the core reads or sets (F0: the constant term at the map's
  /// offset).
  enum class Field { S, Z, dS, dZ, F0 };
  /// out (n×n) = the field of stored block j.
  virtual void read(const Workspace<Scalar>& /*ws*/, int /*j*/, Field /*f*/, Mat<Scalar>& /*out*/) const {}
  virtual void write(Workspace<Scalar>& /*ws*/, int /*j*/, Field /*f*/, const Mat<Scalar>& /*in*/) const {}
  /// The local variables l of stored block j (num_local() of them).
  virtual void read_local(const Workspace<Scalar>& /*ws*/, int /*j*/, Eigen::VectorXd& /*l*/) const {}
  virtual void write_local(Workspace<Scalar>& /*ws*/, int /*j*/, const Eigen::VectorXd& /*l*/) const {}
  /// Groups [g0, g0 + count), count ≤ kBatch, at u = ws.u: with step = {α_p, α_d} first the
  /// last iteration's update S += α_p dS, Z += α_d dZ, l += α_p dl; then per block
  /// Rp = herm(F(u_g, l) − S), Sinv, gl = 𝒜_l*(Z), rdl = d − gl and sums; ws.gu[g] = Σ_j 𝒜_j*(Z).
  /// ok[j] = 0 where S or Z is not positive definite.
  virtual bool residual(Workspace<Scalar>& ws, int g0, int count, const double* step, std::vector<char>& ok) const = 0;
  /// Groups [g0, g0 + count), count ≤ kBatch: Hg[g] = Σ_j (H_uu − H_ul H_ll^-1 H_lu) of the group's
  /// blocks and each block's Hul and HllL, from its Sinv and Z (the block-by-block path also keeps
  /// HllInvHlu); ok[j] = 0 where H_ll is not positive definite.
  virtual bool schur(Workspace<Scalar>& ws, std::vector<Eigen::MatrixXd>& Hg, int g0, int count,
                     std::vector<char>& ok) const = 0;
  /// Groups [g0, g0 + count): Hg[g] = Σ_j H_uu and each block's Hll at S^-1 = Z = I (no
  /// elimination; the norms ‖F_i‖² of the start rule are their diagonals). Kernels may give
  /// ws.local_norms instead of Hll.
  virtual bool norms(Workspace<Scalar>& ws, std::vector<Eigen::MatrixXd>& Hg, int g0, int count) const = 0;
  /// First half of a direction: per block W = target S^-1 - Z - S^-1 Rp Z [- S^-1 dSa dZa unless
  /// predictor], gl, rl = gl - rdl; rg[g] = Σ_j (𝒜_j*(W) - H_ul H_ll^-1 rl). The
  /// predictor's target is 0, and the corrector may form its W from the predictor's (still in ws.W),
  /// or complete what the predictor's direction_back prepared.
  virtual bool direction_rhs(Workspace<Scalar>& ws, std::vector<Eigen::VectorXd>& rg, int g0, int count,
                             bool predictor, double target) const = 0;
  /// The step-length test run inside direction_back on the new direction (a Cholesky test):
  /// failing_p (failing_d) = the blocks whose S + alpha_p dS (Z + alpha_d dZ) is not positive
  /// definite, position by position, lane by lane.
  /// With below: also the blocks whose S + aspire_p dS or Z + aspire_d dZ is not positive
  /// definite (aspire_p ≥ alpha_p, aspire_d ≥ alpha_d), in the same order: the candidates of a
  /// centrality correction.
  struct StepTest {
    double alpha_p = 0, alpha_d = 0;
    std::vector<int>* failing_p = nullptr;
    std::vector<int>* failing_d = nullptr;
    double aspire_p = 0, aspire_d = 0;
    std::vector<int>* below = nullptr;
  };
  /// Second half, from the group steps du: dl = H_ll^-1 (rl - H_lu du), dS = A + Rp and
  /// dZ = herm(W - S^-1 A Z) with A the blocks' linear part at (du, dl); for the predictor also
  /// each block's aff; with test, the step-length test of the new direction. A kernel may move
  /// part of the corrector's direction_rhs into the predictor's pass with test (its W, rl, rg
  /// then hold the corrector's without the target terms); the corrector's call passes its target.
  virtual bool direction_back(Workspace<Scalar>& ws, const std::vector<Eigen::VectorXd>& du, int g0, int count,
                              bool predictor, double target, const StepTest* test) const = 0;
  /// A centrality correction of stored block j's corrector right-hand side: W += Wc and the
  /// local right-hand side += 𝒜_l*(Wc); rgc (its group's size) = 𝒜_u*(Wc) − H_ul H_ll^-1 𝒜_l*(Wc),
  /// the block's part of the reduced right-hand side. Linear in Wc (−Wc undoes it).
  virtual void correct(Workspace<Scalar>& /*ws*/, int /*j*/, const Mat<Scalar>& /*Wc*/, Eigen::VectorXd& /*rgc*/) const {}
  /// The warm start from given x (ws.u with the offset) and l (in the store) for groups [g0, g0 +
  /// count): S = herm F(u, l), lifted by (floor - λ_min) I where λ_min < floor = 1e-3 (1 + max |λ|),
  /// and Z = z_factor S^-1 (the block-by-block path's rule when no Z is given).
  virtual bool warm_start(Workspace<Scalar>& /*ws*/, int /*g0*/, int /*count*/, double /*z_factor*/) const { return false; }
  /// The constant terms F(u, 0) at ws.u (the map's offset) of groups [g0, g0 + count) into the
  /// store, and each block's ‖F(u, 0)‖² into f0_sq (indexed by block).
  virtual bool constant_terms(Workspace<Scalar>& /*ws*/, int /*g0*/, int /*count*/, double* /*f0_sq*/) const { return false; }
  /// The cold start S = s I, Z = z I of groups [g0, g0 + count).
  virtual bool cold_start(Workspace<Scalar>& /*ws*/, int /*g0*/, int /*count*/, double /*s*/, double /*z*/) const { return false; }
  /// The direction (dS, dZ, dl) of every stored block copied into buf (save) or from it back
  /// (restore): how a centrality correction that does not pay is undone.
  virtual void keep_direction(Workspace<Scalar>& /*ws*/, std::vector<double>& /*buf*/, bool /*save*/, int /*threads*/) const {}
};

/// Runs the interior-point iteration on `problem` (options checked first: validate).
template <typename Scalar>
Result run_ipm(const CoreProblem<Scalar>& problem, const Options& options, const WarmStart* warm,
               Workspace<Scalar>& ws);

}  // namespace fdtune::sdp::detail

namespace fdtune::sdp {

struct Workspace::Impl {
  detail::Workspace<std::complex<double>> structured;
  detail::Workspace<double> generic;
};
inline auto& Workspace::structured() { return impl_->structured; }
inline auto& Workspace::generic() { return impl_->generic; }

}  // namespace fdtune::sdp
