// Generic block-angular mode: an SDPA problem mapped onto the interior-point core.
#include "fdtune/engine/sdp/problem.h"

#include "fdtune/engine/types.h"
#include "ipm_core.h"
#include "isa.h"

#include <Eigen/Eigenvalues>

#include <cmath>
#include <map>
#include <memory>
#include <set>
#include <string>

namespace fdtune::sdp {
namespace {

using detail::Block;
using detail::CoordinateMap;

/// A real symmetric block with dense vec(E_t) columns: first the group's shared coordinates,
/// then the block's local variables.
class DenseRealBlock final : public Block<double> {
 public:
  DenseRealBlock(int n, int shared, Eigen::MatrixXd E, Eigen::MatrixXd F0, Eigen::VectorXd local_cost)
      : n_(n), p_(shared), E_(std::move(E)), F0_(std::move(F0)), cost_(std::move(local_cost)) {}
  int size() const override { return n_; }
  int num_local() const override { return static_cast<int>(E_.cols()) - p_; }
  const Eigen::VectorXd& local_cost() const override { return cost_; }
  void value(const Eigen::VectorXd& u, const Eigen::VectorXd& l, Eigen::MatrixXd& F) const override {
    apply(u, l, F);
    F += F0_;
  }
  void apply(const Eigen::VectorXd& du, const Eigen::VectorXd& dl, Eigen::MatrixXd& dF) const override {
    Eigen::VectorXd v(E_.cols());
    v << du, dl;
    const Eigen::VectorXd f = E_ * v;
    dF = Eigen::Map<const Eigen::MatrixXd>(f.data(), n_, n_);
  }
  void adjoint(const Eigen::MatrixXd& W, Eigen::VectorXd& gu, Eigen::VectorXd& gl) const override {
    const Eigen::Map<const Eigen::VectorXd> w(W.data(), W.size());
    const Eigen::VectorXd g = E_.transpose() * w;
    gu += g.head(p_);
    gl = g.tail(num_local());
  }
  void schur(const Eigen::MatrixXd& Sinv, const Eigen::MatrixXd& Z, Eigen::MatrixXd& Huu, Eigen::MatrixXd& Hul,
             Eigen::MatrixXd& Hll) const override {
    const int P = static_cast<int>(E_.cols());
    Eigen::MatrixXd Wm(n_ * n_, P);
    Eigen::MatrixXd t(n_, n_);
    for (int s = 0; s < P; ++s) {
      const Eigen::Map<const Eigen::MatrixXd> Es(E_.col(s).data(), n_, n_);
      t.noalias() = Es * Z;
      Eigen::Map<Eigen::MatrixXd>(Wm.col(s).data(), n_, n_).noalias() = Sinv * t;
    }
    Eigen::MatrixXd H(P, P);
    H.noalias() = E_.transpose() * Wm;
    const Eigen::MatrixXd Hs = 0.5 * (H + H.transpose());
    const int nl = P - p_;
    Huu += Hs.topLeftCorner(p_, p_);
    Hul = Hs.topRightCorner(p_, nl);
    Hll = Hs.bottomRightCorner(nl, nl);
  }

 private:
  int n_, p_;
  Eigen::MatrixXd E_, F0_;
  Eigen::VectorXd cost_;
};

/// Group g = block g sees the shared variables idx_[g].
class SelectionMap final : public CoordinateMap {
 public:
  SelectionMap(int m, std::vector<std::vector<int>> idx) : m_(m), idx_(std::move(idx)) {}
  int num_shared() const override { return m_; }
  int num_groups() const override { return static_cast<int>(idx_.size()); }
  int group_dim(int g) const override { return static_cast<int>(idx_[g].size()); }
  void forward(const Eigen::VectorXd& x, bool, std::vector<Eigen::VectorXd>& u, int) const override {
    u.resize(idx_.size());
    for (size_t g = 0; g < idx_.size(); ++g) {
      u[g].resize(idx_[g].size());
      for (size_t t = 0; t < idx_[g].size(); ++t) u[g](t) = x(idx_[g][t]);
    }
  }
  void adjoint(const std::vector<Eigen::VectorXd>& gu, Eigen::VectorXd& g, int) const override {
    g = Eigen::VectorXd::Zero(m_);
    for (size_t k = 0; k < idx_.size(); ++k)
      for (size_t t = 0; t < idx_[k].size(); ++t) g(idx_[k][t]) += gu[k](t);
  }
  void hessian(const std::vector<Eigen::MatrixXd>& Hu, Eigen::MatrixXd& H, int) const override {
    H = Eigen::MatrixXd::Zero(m_, m_);
    for (size_t k = 0; k < idx_.size(); ++k) {
      const std::vector<int>& id = idx_[k];
      for (size_t a = 0; a < id.size(); ++a)
        for (size_t b = 0; b < id.size(); ++b) H(id[a], id[b]) += Hu[k](a, b);
    }
  }

 private:
  int m_;
  std::vector<std::vector<int>> idx_;
};

/// Expanded block of an SDPA entry: dense blocks keep their index, each diagonal entry of a
/// diagonal block becomes its own 1×1 block.
struct Layout {
  std::vector<int> first;  // first expanded block of each SDPA block
  std::vector<int> size;   // size of each expanded block
  int expanded(const Entry& e) const { return first[e.block] + (size_of_sdpa[e.block] < 0 ? e.row : 0); }
  std::vector<int> size_of_sdpa;
};

Layout make_layout(const SdpaProblem& p) {
  Layout L;
  L.size_of_sdpa = p.block_sizes;
  for (int n : p.block_sizes) {
    L.first.push_back(static_cast<int>(L.size.size()));
    if (n > 0) {
      L.size.push_back(n);
    } else {
      for (int i = 0; i < -n; ++i) L.size.push_back(1);
    }
  }
  return L;
}

}  // namespace

void validate(const SdpaProblem& p) {
  if (p.num_variables < 0) throw_invalid("num_variables", "must be >= 0, got " + std::to_string(p.num_variables));
  if (p.c.size() != p.num_variables)
    throw_invalid("c", "has " + std::to_string(p.c.size()) + " entries, expected num_variables = " +
                           std::to_string(p.num_variables));
  for (Eigen::Index i = 0; i < p.c.size(); ++i)
    if (!std::isfinite(p.c(i))) throw_invalid("c[" + std::to_string(i + 1) + "]", "is not finite");
  if (p.block_sizes.empty()) throw_invalid("block_sizes", "no blocks");
  for (size_t b = 0; b < p.block_sizes.size(); ++b)
    if (p.block_sizes[b] == 0) throw_invalid("block_sizes[" + std::to_string(b + 1) + "]", "is 0");
  for (const Entry& e : p.entries) {
    const std::string where = "entry (matrix " + std::to_string(e.matrix) + ", block " + std::to_string(e.block + 1) +
                              ", " + std::to_string(e.row + 1) + ", " + std::to_string(e.col + 1) + ")";
    if (e.matrix < 0 || e.matrix > p.num_variables)
      throw_invalid(where, "matrix index out of range 0.." + std::to_string(p.num_variables));
    if (e.block < 0 || e.block >= static_cast<int>(p.block_sizes.size()))
      throw_invalid(where, "block index out of range 1.." + std::to_string(p.block_sizes.size()));
    const int n = std::abs(p.block_sizes[e.block]);
    if (e.row < 0 || e.row >= n || e.col < 0 || e.col >= n)
      throw_invalid(where, "row/column out of range 1.." + std::to_string(n));
    if (p.block_sizes[e.block] < 0 && e.row != e.col) throw_invalid(where, "off-diagonal entry in a diagonal block");
    if (!std::isfinite(e.value)) throw_invalid(where, "value is not finite");
  }
}

std::vector<double> block_min_eigenvalues(const SdpaProblem& p, const Eigen::VectorXd& x) {
  validate(p);
  if (x.size() != p.num_variables)
    throw_invalid("x", "has " + std::to_string(x.size()) + " entries, expected " + std::to_string(p.num_variables));
  std::vector<Eigen::MatrixXd> F;
  for (int n : p.block_sizes) F.push_back(Eigen::MatrixXd::Zero(std::abs(n), std::abs(n)));
  for (const Entry& e : p.entries) {
    const double v = e.matrix == 0 ? -e.value : e.value * x(e.matrix - 1);
    F[e.block](e.row, e.col) += v;
    if (e.row != e.col) F[e.block](e.col, e.row) += v;
  }
  std::vector<double> out;
  for (const Eigen::MatrixXd& f : F) {
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(f, Eigen::EigenvaluesOnly);
    out.push_back(eig.eigenvalues().minCoeff());
  }
  return out;
}

Result detail::solve_sdpa(const SdpaProblem& p, const Options& options, const WarmStart* warm) {
  validate(options);
  validate(p);
  const Layout L = make_layout(p);
  const int nb = static_cast<int>(L.size.size());
  const int m = p.num_variables;
  // Which expanded blocks each variable occurs in.
  std::vector<std::set<int>> occurs(m);
  for (const Entry& e : p.entries)
    if (e.matrix > 0 && e.value != 0.0) occurs[e.matrix - 1].insert(L.expanded(e));
  std::vector<int> shared_index(m, -1), local_block(m, -1), local_index(m, -1);
  std::vector<int> shared_vars;
  std::vector<std::vector<int>> locals(nb);
  for (int i = 0; i < m; ++i) {
    if (occurs[i].empty())
      throw_invalid("variable " + std::to_string(i + 1), "occurs in no block (its F_i is zero)");
    if (occurs[i].size() == 1) {
      const int j = *occurs[i].begin();
      local_block[i] = j;
      local_index[i] = static_cast<int>(locals[j].size());
      locals[j].push_back(i);
    } else {
      shared_index[i] = static_cast<int>(shared_vars.size());
      shared_vars.push_back(i);
    }
  }
  // Group coordinates: the shared variables occurring in each block, ascending.
  std::vector<std::vector<int>> idx(nb);
  std::vector<std::map<int, int>> coord_of(nb);
  for (int i : shared_vars)
    for (int j : occurs[i]) {
      coord_of[j][i] = static_cast<int>(idx[j].size());
      idx[j].push_back(shared_index[i]);
    }
  std::vector<Eigen::MatrixXd> E(nb), F0(nb);
  for (int j = 0; j < nb; ++j) {
    const int n = L.size[j];
    E[j] = Eigen::MatrixXd::Zero(n * n, idx[j].size() + locals[j].size());
    F0[j] = Eigen::MatrixXd::Zero(n, n);
  }
  for (const Entry& e : p.entries) {
    const int j = L.expanded(e);
    const int n = L.size[j];
    const int r = p.block_sizes[e.block] < 0 ? 0 : e.row, c = p.block_sizes[e.block] < 0 ? 0 : e.col;
    if (e.matrix == 0) {
      F0[j](r, c) -= e.value;
      if (r != c) F0[j](c, r) -= e.value;
      continue;
    }
    const int i = e.matrix - 1;
    const int col = shared_index[i] >= 0 ? coord_of[j].at(i) : static_cast<int>(idx[j].size()) + local_index[i];
    E[j](r + n * c, col) += e.value;
    if (r != c) E[j](c + n * r, col) += e.value;
  }
  std::vector<std::unique_ptr<DenseRealBlock>> blocks;
  detail::CoreProblem<double> core;
  Eigen::VectorXd cs(shared_vars.size());
  for (size_t s = 0; s < shared_vars.size(); ++s) cs(s) = p.c(shared_vars[s]);
  for (int j = 0; j < nb; ++j) {
    Eigen::VectorXd lc(locals[j].size());
    for (size_t s = 0; s < locals[j].size(); ++s) lc(s) = p.c(locals[j][s]);
    blocks.push_back(std::make_unique<DenseRealBlock>(L.size[j], static_cast<int>(idx[j].size()), std::move(E[j]),
                                                      std::move(F0[j]), std::move(lc)));
    core.blocks.push_back(blocks.back().get());
    core.group_blocks.push_back({j});
  }
  SelectionMap map(static_cast<int>(shared_vars.size()), std::move(idx));
  core.map = &map;
  core.c = cs;
  core.offset = p.objective_offset;
  WarmStart w;
  const WarmStart* wp = nullptr;
  if (warm && warm->x.size() == m) {
    w.x.resize(shared_vars.size());
    for (size_t s = 0; s < shared_vars.size(); ++s) w.x(s) = warm->x(shared_vars[s]);
    w.local.resize(nb);
    for (int j = 0; j < nb; ++j) {
      w.local[j].resize(locals[j].size());
      for (size_t s = 0; s < locals[j].size(); ++s) w.local[j](s) = warm->x(locals[j][s]);
    }
    w.Z = warm->Z;
    if (static_cast<int>(w.Z.size()) != nb) w.Z.clear();
    wp = &w;
  }
  detail::Workspace<double> own;
  Result r = detail::run_ipm(core, options, wp, options.workspace ? options.workspace->generic() : own);
  // the SDPA variables from the core's shared and local ones
  auto to_sdpa = [&](const Eigen::VectorXd& shared, const std::vector<Eigen::VectorXd>& local) {
    Eigen::VectorXd x(m);
    for (int i = 0; i < m; ++i) x(i) = shared_index[i] >= 0 ? shared(shared_index[i]) : local[local_block[i]](local_index[i]);
    return x;
  };
  r.x = to_sdpa(r.x, r.local);
  if (r.snapshot.x.size() > 0) r.snapshot.x = to_sdpa(r.snapshot.x, r.snapshot.local);
  return r;
}

}  // namespace fdtune::sdp
