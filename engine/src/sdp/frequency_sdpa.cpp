// The structured problem in SDPA form: the exact problem the solver solves (to_sdpa) and the
// lifted form for sparse-Schur solvers (to_sdpa_lifted).
#include "fdtune/engine/sdp/frequency_lmi.h"

#include "frequency_problem.h"

#include <utility>
#include <vector>

namespace fdtune::sdp {

using detail::Built;
using detail::build;

namespace {
void add_embedded(SdpaProblem& sp, int matrix, int block, const Eigen::MatrixXcd& H, double sign) {
  const int n = static_cast<int>(H.rows());
  // [Re, -Im; Im, Re], upper triangle.
  for (int c = 0; c < 2 * n; ++c)
    for (int rr = 0; rr <= c; ++rr) {
      const int i = rr % n, j = c % n;
      const bool top = rr < n, left = c < n;
      double v;
      if (top == left) {
        v = H(i, j).real();
      } else if (top) {  // top-right: -Im
        v = -H(i, j).imag();
      } else {
        v = H(i, j).imag();
      }
      v *= sign;
      if (v != 0.0) sp.entries.push_back({matrix, block, rr, c, v});
    }
}
}  // namespace

SdpaExport to_sdpa(const FrequencyLmiProblem& p) {
  validate(p);
  Built B;
  build(p, B);
  SdpaExport ex;
  ex.N = B.N;
  ex.x_p = B.xp;
  SdpaProblem& sp = ex.sdpa;
  const int mz = static_cast<int>(B.N.cols());
  const int nb = static_cast<int>(B.core.blocks.size());
  std::vector<int> local_first(nb);
  int m = mz;
  for (int j = 0; j < nb; ++j) {
    local_first[j] = m;
    m += B.blocks[j]->num_local();
  }
  sp.num_variables = m;
  sp.c = Eigen::VectorXd::Zero(m);
  sp.c.head(mz) = B.core.c;
  for (int j = 0; j < nb; ++j) sp.c.segment(local_first[j], B.blocks[j]->num_local()) = B.blocks[j]->local_cost();
  sp.objective_offset = B.core.offset;
  std::vector<int> group_of(nb);
  for (size_t g = 0; g < B.core.group_blocks.size(); ++g)
    for (int j : B.core.group_blocks[g]) group_of[j] = static_cast<int>(g);
  for (int j = 0; j < nb; ++j) sp.block_sizes.push_back(2 * B.blocks[j]->size());
  // F_0 (SDPA: Σ x_i F_i − F_0), so F_0 = −(constant part).
  std::vector<Eigen::VectorXd> u;
  B.reduced->forward(Eigen::VectorXd::Zero(mz), true, u, 1);
  for (int j = 0; j < nb; ++j) {
    Eigen::MatrixXcd F;
    B.blocks[j]->value(u[group_of[j]], Eigen::VectorXd::Zero(B.blocks[j]->num_local()), F);
    add_embedded(sp, 0, j, F, -1.0);
  }
  for (int i = 0; i < mz; ++i) {
    B.reduced->forward(Eigen::VectorXd::Unit(mz, i), false, u, 1);
    for (int j = 0; j < nb; ++j) {
      Eigen::MatrixXcd F;
      B.blocks[j]->apply(u[group_of[j]], Eigen::VectorXd::Zero(B.blocks[j]->num_local()), F);
      add_embedded(sp, i + 1, j, F, 1.0);
    }
  }
  for (int j = 0; j < nb; ++j) {
    const int nl = B.blocks[j]->num_local();
    const Eigen::VectorXd zero = Eigen::VectorXd::Zero(B.map->group_dim(group_of[j]));
    for (int s = 0; s < nl; ++s) {
      Eigen::MatrixXcd F;
      B.blocks[j]->apply(zero, Eigen::VectorXd::Unit(nl, s), F);
      add_embedded(sp, local_first[j] + s + 1, j, F, 1.0);
    }
  }
  return ex;
}

SdpaProblem to_sdpa_lifted(const FrequencyLmiProblem& p) {
  validate(p);
  Built B;
  build(p, B);
  const int ntheta = B.map->num_shared();
  const int r = p.nu + p.ny, q = p.ny, rq = r * q;
  const int ng = static_cast<int>(B.core.group_blocks.size());
  const int nb = static_cast<int>(B.core.blocks.size());
  const int neq = static_cast<int>(p.A_eq.rows());
  // Variables: θ (1..ntheta), then 2rq lifted coordinates per sample, then the Γ parameters.
  auto uvar = [&](int g, int t) { return ntheta + g * 2 * rq + t + 1; };
  std::vector<int> local_first(nb);
  int m = ntheta + ng * 2 * rq;
  for (int j = 0; j < nb; ++j) {
    local_first[j] = m;
    m += B.blocks[j]->num_local();
  }
  SdpaProblem sp;
  sp.num_variables = m;
  sp.c = Eigen::VectorXd::Zero(m);
  sp.c.head(ntheta) = B.c_theta;
  for (int j = 0; j < nb; ++j) sp.c.segment(local_first[j], B.blocks[j]->num_local()) = B.blocks[j]->local_cost();
  for (int j = 0; j < nb; ++j) sp.block_sizes.push_back(2 * B.blocks[j]->size());
  const int lp = nb;
  const int lp_rows = 2 * (ng * 2 * rq + neq);
  sp.block_sizes.push_back(-lp_rows);
  std::vector<int> group_of(nb);
  for (int g = 0; g < ng; ++g)
    for (int j : B.core.group_blocks[g]) group_of[j] = g;
  const int gdim = B.map->group_dim(0);
  for (int j = 0; j < nb; ++j) {
    const int nl = B.blocks[j]->num_local();
    const Eigen::VectorXd zl = Eigen::VectorXd::Zero(nl);
    Eigen::MatrixXcd F;
    B.blocks[j]->value(Eigen::VectorXd::Zero(gdim), zl, F);
    add_embedded(sp, 0, j, F, -1.0);
    for (int t = 0; t < gdim; ++t) {
      B.blocks[j]->apply(Eigen::VectorXd::Unit(gdim, t), zl, F);
      const int var = t < 2 * rq ? uvar(group_of[j], t) : ntheta;  // γ is the last θ entry
      add_embedded(sp, var, j, F, 1.0);
    }
    for (int s = 0; s < nl; ++s) {
      B.blocks[j]->apply(Eigen::VectorXd::Zero(gdim), Eigen::VectorXd::Unit(nl, s), F);
      add_embedded(sp, local_first[j] + s + 1, j, F, 1.0);
    }
  }
  // Ties u_kt = (P_k θ)_t and the equalities, each as a pair of opposite inequalities.
  int row = 0;
  auto pair = [&](const std::vector<std::pair<int, double>>& terms, double rhs) {
    for (double sign : {1.0, -1.0}) {
      for (const auto& [var, coef] : terms)
        if (coef != 0.0) sp.entries.push_back({var, lp, row, row, sign * coef});
      if (rhs != 0.0) sp.entries.push_back({0, lp, row, row, sign * rhs});
      ++row;
    }
  };
  int g = 0;
  int off = 0;
  std::vector<int> offs;
  for (int b = 0; b < q; ++b) {
    offs.push_back(off);
    off += r * p.column_params[b];
  }
  for (const auto& pt : p.points) {
    std::vector<Eigen::MatrixXcd> a;
    for (int b = 0; b < q; ++b) a.push_back(pt.basis[b] * pt.lift[b].transpose());
    for (size_t k = 0; k < pt.samples.size(); ++k, ++g)
      for (int part = 0; part < 2; ++part)
        for (int b = 0; b < q; ++b)
          for (int i = 0; i < r; ++i) {
            std::vector<std::pair<int, double>> terms{{uvar(g, part * rq + i + r * b), 1.0}};
            for (int c = 0; c < p.column_params[b]; ++c) {
              const cd v = a[b](static_cast<Eigen::Index>(k), c);
              terms.push_back({offs[b] + i + r * c + 1, -(part == 0 ? v.real() : v.imag())});
            }
            pair(terms, 0.0);
          }
  }
  for (int e = 0; e < neq; ++e) {
    std::vector<std::pair<int, double>> terms;
    for (int i = 0; i < p.A_eq.cols(); ++i) terms.push_back({i + 1, p.A_eq(e, i)});
    pair(terms, p.b_eq(e));
  }
  return sp;
}

}  // namespace fdtune::sdp
