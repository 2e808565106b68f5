// The certification of the H∞ constraints on the measured grid (certify.h).
#include "certify.h"

#include "../parallel.h"

#include "fdtune/engine/weights.h"

#include <algorithm>
#include <cmath>

namespace fdtune::synthesis::detail {

SampleFill scalar_weights_fill(const std::vector<Objective>& objectives, const VectorXd& frequencies_rad_s) {
  std::vector<VectorXcd> w;
  for (const Objective& o : objectives) w.push_back(evaluate_weight(o.weight, frequencies_rad_s));
  return [w = std::move(w)](size_t, Eigen::Index i, Sample& s) {
    for (const VectorXcd& wo : w) s.W.push_back(wo(i));
  };
}

MeasuredStage measured_stage(const FrequencyResponseSet& frf, const std::vector<PointData>& design_pts, const std::vector<int>& design_indices,
                             const std::vector<Objective>& objectives, const Parametrization& par, const SampleFill& fill, int threads) {
  MeasuredStage m;
  m.frequencies = frf.frequencies_rad_s();
  const Eigen::Index nf = m.frequencies.size();
  m.pts.resize(design_pts.size());
  for (size_t p = 0; p < design_pts.size(); ++p) {
    PointData& pt = m.pts[p];
    pt.name = design_pts[p].name;
    pt.value = design_pts[p].value;
    pt.sigma = design_pts[p].sigma;
    for (Eigen::Index i = 0; i < nf; ++i) {
      Sample s;
      s.z = std::exp(cd(0, m.frequencies(i) * frf.sample_time));
      s.P = frf.operating_points[p].response[static_cast<size_t>(i)];
      fill(p, i, s);
      s.hinf_only = true;
      pt.samples.push_back(std::move(s));
    }
  }
  m.coords = coordinates_of(par, m.pts, threads);
  m.stage.objectives = &objectives;
  m.in_problem.assign(static_cast<size_t>(nf), false);
  for (int i : design_indices) m.in_problem[static_cast<size_t>(i)] = true;
  return m;
}

std::vector<std::vector<MatrixXcd>> sensitivities(const Parametrization& par, const VectorXd& x, const std::vector<PointData>& pts,
                                                  const Coordinates& coords, int threads) {
  std::vector<std::vector<MatrixXcd>> S(pts.size());
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), threads, [&](int pi, int) {  // each point its own slots
    const size_t p = static_cast<size_t>(pi);
    for (size_t k = 0; k < pts[p].samples.size(); ++k) {
      const MatrixXcd U = coords.factors(par, x, p, k);
      const MatrixXcd Y = U.bottomRows(par.nin), Phi = Y + pts[p].samples[k].P * U.topRows(par.nout);
      S[p].push_back(Phi.transpose().partialPivLu().solve(Y.transpose()).transpose());  // Y Φ⁻¹
    }
  });
  return S;
}

CertifyCheck check_measured(const Parametrization& par, const VectorXd& x, const MeasuredStage& m, double tolerance, int threads) {
  StageData st = m.stage;
  st.coords = &m.coords;
  if (st.feedforward) st.S = &m.S;
  const Evaluation ev = evaluate(par, x, m.pts, st, VectorXd(), threads, true);
  CertifyCheck c;
  const size_t nf = m.in_problem.size();
  std::vector<bool> bad(nf, false);
  for (size_t p = 0; p < ev.ratios.size(); ++p)
    for (size_t i = 0; i < ev.ratios[p].size(); ++i) {
      const SampleRatio& r = ev.ratios[p][i];
      if (r.objective < 0) continue;
      if (c.objective < 0 || r.ratio > c.worst) {
        c.worst = r.ratio;
        c.point = static_cast<int>(p);
        c.sample = static_cast<int>(i);
        c.objective = r.objective;
      }
      // (NaN counts as a violation: a singular Φ at a measured sample is no certificate)
      if (!(r.ratio <= 1 + tolerance)) bad[i] = true;
    }
  for (size_t i = 0; i < nf; ++i)
    if (bad[i]) c.violating.push_back(static_cast<int>(i));
  return c;
}

std::vector<int> samples_to_add(const CertifyCheck& check, const MeasuredStage& m) {
  const int nf = static_cast<int>(m.in_problem.size());
  std::vector<bool> take(static_cast<size_t>(nf), false);
  for (int i : check.violating)
    for (int j = std::max(0, i - kCertifyNeighbours); j <= std::min(nf - 1, i + kCertifyNeighbours); ++j)
      if (!m.in_problem[static_cast<size_t>(j)]) take[static_cast<size_t>(j)] = true;
  std::vector<int> out;
  for (int i = 0; i < nf; ++i)
    if (take[static_cast<size_t>(i)]) out.push_back(i);
  return out;
}

void add_samples(MeasuredStage& m, const std::vector<int>& idx, std::vector<PointData>& pts, Coordinates& coords,
                 std::vector<std::vector<MatrixXcd>>* S) {
  for (size_t p = 0; p < pts.size(); ++p)
    for (int i : idx) {
      const size_t k = static_cast<size_t>(i);
      pts[p].samples.push_back(m.pts[p].samples[k]);
      coords.a[p].push_back(m.coords.a[p][k]);
      if (S) (*S)[p].push_back(m.S[p][k]);
    }
  for (int i : idx) {
    m.in_problem[static_cast<size_t>(i)] = true;
    m.added.push_back(i);
  }
}

std::vector<VectorXd> extend_locals(const sdp::FrequencyLmiProblem& before, const std::vector<VectorXd>& locals,
                                    const sdp::FrequencyLmiProblem& now) {
  std::vector<VectorXd> out;
  size_t j = 0;
  for (size_t p = 0; p < now.points.size(); ++p) {
    size_t old_blocks = 0, new_blocks = 0;
    for (const auto& s : before.points[p].samples) old_blocks += s.size();
    for (const auto& s : now.points[p].samples) new_blocks += s.size();
    if (j + old_blocks > locals.size()) return {};
    out.insert(out.end(), locals.begin() + static_cast<std::ptrdiff_t>(j), locals.begin() + static_cast<std::ptrdiff_t>(j + old_blocks));
    out.resize(out.size() + (new_blocks - old_blocks));
    j += old_blocks;
  }
  return j == locals.size() ? out : std::vector<VectorXd>();
}

}  // namespace fdtune::synthesis::detail
