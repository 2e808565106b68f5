// The design's per-point report and reduction (design_report.h).
#include "design_report.h"

#include "../parallel.h"

#include "fdtune/engine/loop_analysis.h"
#include "fdtune/engine/reduction.h"
#include "fdtune/engine/types.h"
#include "fdtune/engine/weights.h"

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <exception>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>

namespace fdtune::synthesis::detail {
namespace {

MatrixXd singular_value_rows(const std::vector<MatrixXcd>& T) {
  if (T.empty()) return MatrixXd();
  const Eigen::Index m = std::min(T.front().rows(), T.front().cols());
  MatrixXd sv(static_cast<Eigen::Index>(T.size()), m);
  for (size_t k = 0; k < T.size(); ++k) sv.row(static_cast<Eigen::Index>(k)) = Eigen::JacobiSVD<MatrixXcd>(T[k]).singularValues().transpose();
  return sv;
}

/// Closed-loop channel values on a grid from K, F state-space responses.
struct LoopValues {
  std::vector<MatrixXcd> S, K, F;
};

/// A feedback channel's value from S = (I + P K)⁻¹, K and P at one frequency.
MatrixXcd feedback_channel(const std::string& ch, const MatrixXcd& S, const MatrixXcd& K, const MatrixXcd& P) {
  if (ch == "T_yd") return S;
  if (ch == "T_yv") return MatrixXcd::Identity(S.rows(), S.cols()) - S;
  if (ch == "T_ud") return K * S;
  if (ch == "SG") return S * P;
  return K * S * P;  // KSG
}

/// gain W_L F_l(G, K) W_R of a generalized plant's value G (z and w first) at frequency index k.
MatrixXcd weighted_lft(const Objective& ob, const ObjectiveWeights& w, size_t k, const MatrixXcd& G, const MatrixXcd& K, int nz, int nw) {
  const Eigen::Index ny = G.rows() - nz, nu = G.cols() - nw;
  const MatrixXcd P22 = G.bottomRightCorner(ny, nu);
  const MatrixXcd T = G.topLeftCorner(nz, nw) +
                      G.topRightCorner(nz, nu) * K * (MatrixXcd::Identity(ny, ny) - P22 * K).partialPivLu().solve(G.bottomLeftCorner(ny, nw));
  return ob.blocks[0][0].gain * w.left[0][k] * T * w.right[0][k];
}

/// The weighted block matrix [gain W_L T W_R] of a feedback objective at frequency index k.
MatrixXcd weighted_blocks(const Objective& ob, const ObjectiveWeights& w, size_t k, const MatrixXcd& S, const MatrixXcd& K,
                          const MatrixXcd& P) {
  std::vector<std::vector<MatrixXcd>> grid;
  Eigen::Index nz = 0, m = 0;
  for (size_t r = 0; r < ob.blocks.size(); ++r) {
    std::vector<MatrixXcd> row;
    for (size_t c = 0; c < ob.blocks[r].size(); ++c) {
      const ChannelTerm& t = ob.blocks[r][c];
      row.push_back(t.gain * w.left[r][k] * feedback_channel(t.channel, S, K, P) * w.right[c][k]);
    }
    nz += row.front().rows();
    if (r == 0)
      for (const MatrixXcd& b : row) m += b.cols();
    grid.push_back(std::move(row));
  }
  MatrixXcd T(nz, m);
  Eigen::Index i = 0;
  for (const auto& row : grid) {
    Eigen::Index j = 0;
    for (const MatrixXcd& b : row) {
      T.block(i, j, b.rows(), b.cols()) = b;
      j += b.cols();
    }
    i += row.front().rows();
  }
  return T;
}

/// A channel's values on the grid: feedback objectives without a scalar weight weighted (their
/// weights w), the others unweighted.
std::vector<MatrixXcd> channel_on_grid(const Objective& ob, const ObjectiveWeights* w, const std::vector<MatrixXcd>& P, const LoopValues& lv,
                                       const std::vector<cd>& zs, int preview, const std::vector<MatrixXcd>* G, int nz, int nw) {
  const std::string& ch = ob.channel;
  std::vector<MatrixXcd> out;
  for (size_t k = 0; k < P.size(); ++k) {
    const MatrixXcd& S = lv.S[k];
    const MatrixXcd I = MatrixXcd::Identity(S.rows(), S.cols());
    const cd d = std::pow(zs[k], -preview);
    if (ch == "F_l") out.push_back(weighted_lft(ob, *w, k, (*G)[k], lv.K[k], nz, nw));
    else if (w) out.push_back(weighted_blocks(ob, *w, k, S, lv.K[k], P[k]));
    else if (ch != "T_eyd" && ch != "T_yyd") out.push_back(feedback_channel(ch, S, lv.K[k], P[k]));
    else if (ch == "T_eyd") out.push_back(S * (d * I - P[k] * lv.F[k]));
    else out.push_back(S * P[k] * (lv.K[k] * d + lv.F[k]));
  }
  return out;
}

double channel_h2(const std::vector<MatrixXcd>& T, const VectorXcd& W, const VectorXd& quad) {
  double j = 0;
  for (size_t k = 0; k < T.size(); ++k) j += quad(static_cast<Eigen::Index>(k)) * std::norm(W(static_cast<Eigen::Index>(k))) * T[k].squaredNorm();
  return j;
}

/// One point's share of the report (merged in point order).
struct Outcome {
  PointReport report;
  std::optional<ReductionReport> reduction;
  std::string note, where;  ///< a reduction's failure; where the worst H∞ ratio is
  double hinf = 0;
  std::exception_ptr error;
};

/// The report's context: the measured grid, its weights and the objectives of both stages.
class PointAnalysis {
 public:
  PointAnalysis(const FrequencyResponseSet& frf, const DesignSpec& spec, const std::vector<int>& didx, const DesignResult& res,
                const FrequencyResponseSet* generalized)
      : frf_(frf), spec_(spec), didx_(didx), res_(res), generalized_(generalized), om_all_(res.check_frequencies), om_(res.design_frequencies),
        ny_(static_cast<int>(frf.ny())) {
    const double ts = frf.sample_time;
    for (Eigen::Index k = 0; k < om_all_.size(); ++k) zc_.push_back(std::exp(cd(0, om_all_(k) * ts)));
    quad_check_ = h2_weights(om_all_, ts);
    for (const Objective& o : spec.objectives) all_obj_.push_back(&o);
    if (res.feedforward)
      for (const Objective& o : spec.feedforward.objectives) all_obj_.push_back(&o);
    for (const Objective* o : all_obj_) {
      wcheck_.push_back(evaluate_weight(o->weight, om_all_));  // (the constant 1 without a scalar weight)
      matrix_weights_.push_back(o->scalar_weight ? std::nullopt
                                                 : std::optional<ObjectiveWeights>(objective_weights(*o, ny_, static_cast<int>(frf.nu()), om_all_,
                                                                                        spec.generalized.performance_outputs, spec.generalized.exogenous_inputs)));
    }
  }

  /// One point's report and reduction (independent of the other points).
  Outcome point(const PointData& pt, size_t p) const {
    Outcome o;
    PointReport& pr = o.report;
    pr.name = pt.name;
    pr.scheduling_value = pt.value;
    pr.sigma = pt.sigma;
    pr.controller = minimal_realization(res_.feedback.quotient(pt.sigma));
    if (res_.feedforward) pr.feedforward = minimal_realization(res_.feedforward->quotient(pt.sigma));
    const std::vector<MatrixXcd>& P = frf_.operating_points[p].response;
    double h2 = 0, hinf = 0;
    std::string where;
    const std::vector<MatrixXcd>* G = generalized_ ? &generalized_->operating_points[p].response : nullptr;
    metrics(pr.controller, pr.feedforward, P, G, h2, hinf, &where, &pr.check_grid, &pr.design_grid);
    o.hinf = hinf;
    o.where = pr.name + "/" + where;
    const FrequencyResponse Pf = frf_.response(p);
    const LoopReport loop = analyze_loop(Pf, pr.controller, loop_options());
    pr.stable = loop.stable();
    pr.closed_loop_unstable = loop.nyquist.closed_loop_unstable;
    pr.margins = loop.margins;
    pr.max_sensitivity = std::pow(10.0, loop.peaks.max_sensitivity_db / 20);
    pr.max_complementary = std::pow(10.0, loop.peaks.max_complementary_db / 20);
    if (spec_.reduction_order > 0) o.reduction = reduce(pr, loop, P, G, Pf, h2, hinf, o.note);
    return o;
  }

 private:
  /// Balanced truncation of the point's controller to spec.reduction_order (at least its unstable
  /// part and integrators), compared before and after on the measured grid.
  ReductionReport reduce(const PointReport& pr, const LoopReport& loop, const std::vector<MatrixXcd>& P, const std::vector<MatrixXcd>* G,
                         const FrequencyResponse& Pf,
                         double h2, double hinf, std::string& note) const {
    ReductionReport rr;
    rr.point = pr.name;
    rr.order_before = static_cast<int>(pr.controller.states());
    rr.objective_before = h2;
    rr.hinf_before = hinf;
    rr.min_phase_margin_before = loop.min_phase_margin_deg();
    const PoleCount pk = count_poles(pr.controller);
    const Eigen::Index order = std::clamp<Eigen::Index>(spec_.reduction_order, pk.unstable + pk.integrators, pr.controller.states());
    try {
      const BalancedTruncationResult bt = balanced_truncation(pr.controller, order);
      rr.order_after = static_cast<int>(bt.reduced.states());
      rr.error_bound = bt.error_bound;
      double h2r = 0, hinfr = 0;
      metrics(bt.reduced, pr.feedforward, P, G, h2r, hinfr, nullptr, nullptr, nullptr);
      rr.objective_after = h2r;
      rr.hinf_after = hinfr;
      const LoopReport reduced = analyze_loop(Pf, bt.reduced, loop_options());
      rr.min_phase_margin_after = reduced.min_phase_margin_deg();
      rr.stable_after = reduced.stable();
    } catch (const std::invalid_argument& e) {
      rr.order_after = rr.order_before;
      note = std::string("reduction at ") + pr.name + ": " + e.what();
    }
    return rr;
  }

  /// The plant's unstable poles the FRF cannot show (the spec's count).
  LoopOptions loop_options() const { return {.plant = {.unstable = spec_.plant_unstable_poles}}; }

  LoopValues loop_values(const StateSpace& K, const std::optional<StateSpace>& F, const std::vector<MatrixXcd>& P) const {
    LoopValues lv;
    lv.K = evaluate_on(K, zc_);
    if (F) lv.F = evaluate_on(*F, zc_);
    for (size_t k = 0; k < zc_.size(); ++k) lv.S.push_back((MatrixXcd::Identity(ny_, ny_) + P[k] * lv.K[k]).inverse());
    return lv;
  }

  /// The H2 objective (feedback objectives) and the worst H∞ ratio of K, F on the measured grid;
  /// optionally where that worst ratio is and every channel on both grids.
  void metrics(const StateSpace& K, const std::optional<StateSpace>& F, const std::vector<MatrixXcd>& P, const std::vector<MatrixXcd>* G,
               double& h2, double& hinf,
               std::string* where, std::vector<ChannelResponse>* check, std::vector<ChannelResponse>* design) const {
    const LoopValues lv = loop_values(K, F, P);
    h2 = 0;
    hinf = 0;
    for (size_t o = 0; o < all_obj_.size(); ++o) {
      const bool is_fb = o < spec_.objectives.size();
      const std::vector<MatrixXcd> T =
          channel_on_grid(*all_obj_[o], matrix_weights_[o] ? &*matrix_weights_[o] : nullptr, P, lv, zc_, res_.preview_horizon, G,
                          spec_.generalized.performance_outputs, spec_.generalized.exogenous_inputs);
      if (all_obj_[o]->norm == Norm::H2 && is_fb) h2 += channel_h2(T, wcheck_[o], quad_check_);
      ChannelResponse cr;
      cr.channel = all_obj_[o]->channel;
      cr.norm = all_obj_[o]->norm;
      cr.frequencies = om_all_;
      cr.singular_values = singular_value_rows(T);
      cr.bound = wcheck_[o].cwiseAbs().cwiseInverse();
      for (size_t k = 0; k < T.size(); ++k) {
        const double v = cr.singular_values(static_cast<Eigen::Index>(k), 0) * std::abs(wcheck_[o](static_cast<Eigen::Index>(k)));
        if (v > cr.peak_ratio) {
          cr.peak_ratio = v;
          cr.peak_frequency = om_all_(static_cast<Eigen::Index>(k));
        }
      }
      if (cr.norm == Norm::Hinf && cr.peak_ratio > hinf) {
        hinf = cr.peak_ratio;
        if (where) *where = cr.channel + " at " + format_number(cr.peak_frequency) + " rad/s";
      }
      if (design) design->push_back(on_design_grid(cr));
      if (check) check->push_back(std::move(cr));
    }
  }

  /// A channel's measured-grid response restricted to the design grid.
  ChannelResponse on_design_grid(const ChannelResponse& cr) const {
    ChannelResponse dr = cr;
    dr.frequencies = om_;
    dr.singular_values.resize(static_cast<Eigen::Index>(didx_.size()), cr.singular_values.cols());
    dr.bound.resize(static_cast<Eigen::Index>(didx_.size()));
    dr.peak_ratio = 0;
    for (size_t k = 0; k < didx_.size(); ++k) {
      dr.singular_values.row(static_cast<Eigen::Index>(k)) = cr.singular_values.row(didx_[k]);
      dr.bound(static_cast<Eigen::Index>(k)) = cr.bound(didx_[k]);
      const double v = dr.singular_values(static_cast<Eigen::Index>(k), 0) / dr.bound(static_cast<Eigen::Index>(k));
      if (v > dr.peak_ratio) {
        dr.peak_ratio = v;
        dr.peak_frequency = om_(static_cast<Eigen::Index>(k));
      }
    }
    return dr;
  }

  const FrequencyResponseSet& frf_;
  const DesignSpec& spec_;
  const std::vector<int>& didx_;
  const DesignResult& res_;
  const FrequencyResponseSet* generalized_;  ///< the generalized plant (frf_ is its −P22), or null
  const VectorXd &om_all_, &om_;
  const int ny_;
  std::vector<cd> zc_;
  VectorXd quad_check_;
  std::vector<const Objective*> all_obj_;
  std::vector<VectorXcd> wcheck_;
  std::vector<std::optional<ObjectiveWeights>> matrix_weights_;  ///< objectives without a scalar weight, on the check grid
};

}  // namespace

void report_points(const FrequencyResponseSet& frf, const DesignSpec& spec, const std::vector<PointData>& pts,
                   const std::vector<int>& didx, DesignResult& res, const FrequencyResponseSet* generalized) {
  const PointAnalysis analysis(frf, spec, didx, res, generalized);
  // The points in parallel (each writes its own slot), merged in point order: the result does
  // not depend on the thread count.
  std::vector<Outcome> out(pts.size());
  fdtune::detail::parallel_for(static_cast<int>(pts.size()), spec.threads, [&](int pi, int) {
    const size_t p = static_cast<size_t>(pi);
    try {
      out[p] = analysis.point(pts[p], p);
    } catch (...) {
      out[p].error = std::current_exception();
    }
  });
  for (Outcome& o : out) {
    if (o.error) std::rethrow_exception(o.error);
    if (o.hinf > res.worst_hinf_check) {
      res.worst_hinf_check = o.hinf;
      res.worst_hinf_where = o.where;
    }
    if (!o.note.empty()) res.message += (res.message.empty() ? "" : "; ") + o.note;
    if (o.reduction) res.reduction.push_back(*o.reduction);
    res.points.push_back(std::move(o.report));
  }
}

}  // namespace fdtune::synthesis::detail
