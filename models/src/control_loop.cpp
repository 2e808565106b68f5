#include "fdtune/models/control_loop.h"

#include "fdtune/engine/types.h"
#include "fdtune/models/hilbert_reference.h"

#include <cmath>

namespace fdtune::models {
namespace {

void check_controller(const StateSpace& s, double ts, const std::string& field) {
  if (s.inputs() != 3 || s.outputs() != 3)
    throw_invalid(field, "expected 3 inputs and 3 outputs, got " + std::to_string(s.inputs()) + " and " + std::to_string(s.outputs()));
  if (std::abs(s.sample_time - ts) > 1e-12 * ts)
    throw_invalid(field + ".sample_time", "expected " + format_number(ts) + " s (the loop's), got " + format_number(s.sample_time));
}

}  // namespace

ScheduledController::ScheduledController(Schedule feedback, std::optional<Schedule> feedforward, double sample_time, int preview)
    : feedback_(std::move(feedback)), feedforward_(std::move(feedforward)), sample_time_(sample_time), preview_(preview) {
  if (!feedback_) throw_invalid("feedback", "is empty");
  if (!(sample_time > 0.0)) throw_invalid("sample_time", "must be > 0 s, got " + format_number(sample_time));
  if (preview < 0) throw_invalid("preview_horizon", "must be ≥ 0 samples, got " + std::to_string(preview));
}

ScheduledController ScheduledController::fixed(const StateSpace& feedback, std::optional<StateSpace> feedforward, int preview) {
  std::optional<Schedule> ff;
  if (feedforward) ff = [f = *feedforward](const Eigen::Vector3d&) { return f; };
  return ScheduledController([k = feedback](const Eigen::Vector3d&) { return k; }, ff, feedback.sample_time, preview);
}

void ScheduledController::reset() {
  started_ = false;
  xk_.resize(0);
  xf_.resize(0);
}

Eigen::Vector3d ScheduledController::update(const Eigen::Vector3d& r, const Eigen::Vector3d& r_ahead, const Eigen::Vector3d& y) {
  const StateSpace k = feedback_(y);
  check_controller(k, sample_time_, "feedback");
  std::optional<StateSpace> f;
  if (feedforward_) {
    f = (*feedforward_)(y);
    check_controller(*f, sample_time_, "feedforward");
  }
  if (!started_) {
    xk_ = Eigen::VectorXd::Zero(k.states());
    xf_ = Eigen::VectorXd::Zero(f ? f->states() : 0);
    offset_ = r;
    started_ = true;
  }
  if (k.states() != xk_.size()) throw_invalid("feedback", "its order changed from " + std::to_string(xk_.size()) + " to " + std::to_string(k.states()));
  if (f && f->states() != xf_.size()) throw_invalid("feedforward", "its order changed from " + std::to_string(xf_.size()) + " to " + std::to_string(f->states()));
  const Eigen::Vector3d e = r - y;
  Eigen::Vector3d u = k.C * xk_ + k.D * e;
  xk_ = k.A * xk_ + k.B * e;
  if (f) {
    const Eigen::Vector3d d = r_ahead - offset_;
    u += offset_ + f->C * xf_ + f->D * d;
    xf_ = f->A * xf_ + f->B * d;
  } else {
    u += r_ahead;
  }
  return u;
}

TrackingRun run_tracking(CylindricalRig& rig, TrackingController& controller, const Eigen::MatrixXd& reference,
                         const std::function<void(Eigen::Index, Eigen::Index)>& progress, const std::atomic<bool>* cancel,
                         Eigen::Index settle_samples) {
  if (reference.cols() != 3) throw_invalid("reference", "expected T × 3 [r, θ, h], got " + std::to_string(reference.cols()) + " columns");
  if (reference.rows() < 1) throw_invalid("reference", "is empty");
  if (!reference.allFinite()) throw_invalid("reference", "holds a non-finite value");
  if (settle_samples < 0) throw_invalid("settle_samples", "must be ≥ 0, got " + std::to_string(settle_samples));
  const Eigen::Index n = reference.rows();
  const Eigen::Index na = controller.preview_horizon();
  TrackingRun run;
  run.time.resize(n);
  run.y.resize(n, 3);
  run.u.resize(n, 3);
  rig.reset(reference.row(0).transpose());
  controller.reset();
  // y before the first sample: the rest pose as the encoders read it.
  Eigen::Vector3d y = rig.measured_output();
  const Eigen::Vector3d start = reference.row(0).transpose();
  for (Eigen::Index s = 0; s < settle_samples; ++s) {
    if (cancel && cancel->load(std::memory_order_relaxed)) break;
    const Eigen::Index ahead = s + na - settle_samples;  // the sample's preview on the extended reference
    const Eigen::Vector3d u = controller.update(start, ahead < 0 ? start : Eigen::Vector3d(reference.row(std::min(ahead, n - 1)).transpose()), y);
    if (!u.allFinite()) throw_invalid("controller", "returned a non-finite command while settling");
    y = rig.step(u);
  }
  const double t0 = rig.time();
  run.y0 = y;
  Eigen::Index done = n;
  for (Eigen::Index t = 0; t < n; ++t) {
    if (cancel && cancel->load(std::memory_order_relaxed)) {
      run.cancelled = true;
      done = t;
      break;
    }
    const Eigen::Vector3d r = reference.row(t).transpose();
    const Eigen::Vector3d ahead = reference.row(std::min(t + na, n - 1)).transpose();
    const Eigen::Vector3d u = controller.update(r, ahead, y);
    if (!u.allFinite()) throw_invalid("controller", "returned a non-finite command at sample " + std::to_string(t));
    y = rig.step(u);
    run.u.row(t) = u.transpose();
    run.y.row(t) = y.transpose();
    run.time(t) = rig.time() - t0;
    if (progress && (t + 1) % 1000 == 0) progress(t + 1, n);
  }
  if (done < n) {
    run.time.conservativeResize(done);
    run.y.conservativeResize(done, 3);
    run.u.conservativeResize(done, 3);
  }
  // y_t is measured at the end of sample t, i.e. at the time of reference row t + 1.
  run.reference.resize(done, 3);
  for (Eigen::Index t = 0; t < done; ++t) run.reference.row(t) = reference.row(std::min(t + 1, n - 1));
  run.deviation = tracking_deviation(run.reference, run.y);
  run.l2 = run.deviation.norm();
  run.rms = done > 0 ? run.l2 / std::sqrt(static_cast<double>(done)) : 0.0;
  run.max = done > 0 ? run.deviation.maxCoeff() : 0.0;
  run.saturated = rig.saturated();
  run.longest_saturation_s = rig.longest_saturation_s();
  return run;
}

}  // namespace fdtune::models
