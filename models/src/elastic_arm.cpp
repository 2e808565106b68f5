// Simbody translation unit: compiled as C++17 (see models/CMakeLists.txt). No Eigen here.
//
// Frames: the vertical plane is ground x-y, gravity along −y, every joint axis along z. The upper
// arm turns about ground z by q1 and extends along its own +x; the forearm turns about the upper
// arm's z at x = l1 by q2 and extends along its own +x to the payload point at x = l2. The two
// rotors are separate bodies pinned to ground about z (reduced model: their angular velocity is
// their own spinning only), with their mass on the axis, so gravity does no work on them.
// The springs K(θ − q), the frictions and the motor torque are one custom mobility force.
#include "fdtune/models/elastic_arm.h"

#include <Simbody.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

struct Bodies {
  std::array<SimTK::MobilizedBody, 2> links;
  std::array<SimTK::MobilizedBody, 2> rotors;
};

// What drives the motors; owned by Impl, read (and τ written back) by the force element.
struct Drive {
  InnerLoop mode = InnerLoop::Continuous;
  Vector2 command{};     // u, rad/s²
  Vector2 held{};        // τ held (Off, Sampled), N·m
  mutable Vector2 applied{};  // τ of the last force evaluation (after saturation)
};

Vector2 saturated(const ElasticArmParameters& p, bool saturate, Vector2 tau) {
  if (!saturate) return tau;
  for (std::size_t i = 0; i < 2; ++i) tau[i] = std::clamp(tau[i], -p.joints[i].torque_limit, p.joints[i].torque_limit);
  return tau;
}

// Springs ½(θ−q)ᵀK(θ−q), viscous frictions F_v q̇ (link) and F_vm θ̇ (motor), motor torque τ.
class Transmission : public SimTK::Force::Custom::Implementation {
 public:
  Transmission(const ElasticArmParameters& plant, const ElasticArmParameters& rigid, const Bodies& bodies,
               const ElasticArmSimulation::Options& options, const Drive* drive)
      : p_(plant), rigid_(rigid), bodies_(bodies), options_(options), drive_(drive) {}

  void calcForce(const SimTK::State& s, SimTK::Vector_<SimTK::SpatialVec>&, SimTK::Vector_<SimTK::Vec3>&,
                 SimTK::Vector& mobility_forces) const override {
    Vector2 q{}, theta{}, q_dot{}, theta_dot{};
    for (std::size_t i = 0; i < 2; ++i) {
      q[i] = bodies_.links[i].getOneQ(s, 0);
      theta[i] = bodies_.rotors[i].getOneQ(s, 0);
      q_dot[i] = bodies_.links[i].getOneU(s, 0);
      theta_dot[i] = bodies_.rotors[i].getOneU(s, 0);
    }
    Vector2 tau = drive_->held;
    if (drive_->mode == InnerLoop::Continuous) tau = linearizing_torque(rigid_, theta, theta_dot, drive_->command);
    tau = saturated(p_, options_.saturate, tau);
    drive_->applied = tau;
    for (std::size_t i = 0; i < 2; ++i) {
      const ElasticJointParameters& j = p_.joints[i];
      const double spring = j.stiffness * (theta[i] - q[i]);
      double link = spring, motor = tau[i] - spring;
      if (options_.friction) {
        link -= j.joint_friction * q_dot[i];
        motor -= j.motor_friction * theta_dot[i];
      }
      bodies_.links[i].applyOneMobilityForce(s, 0, link, mobility_forces);
      bodies_.rotors[i].applyOneMobilityForce(s, 0, motor, mobility_forces);
    }
  }

  SimTK::Real calcPotentialEnergy(const SimTK::State& s) const override {
    double energy = 0.0;
    for (std::size_t i = 0; i < 2; ++i) {
      const double d = bodies_.rotors[i].getOneQ(s, 0) - bodies_.links[i].getOneQ(s, 0);
      energy += 0.5 * p_.joints[i].stiffness * d * d;
    }
    return energy;
  }

  bool dependsOnlyOnPositions() const override { return false; }

 private:
  ElasticArmParameters p_;
  ElasticArmParameters rigid_;
  Bodies bodies_;
  ElasticArmSimulation::Options options_;
  const Drive* drive_;
};

// A link whose frame has its origin on the joint axis, x along the link, z along the axis.
SimTK::MassProperties link_mass(const ElasticLinkParameters& l, double point_mass, double point_x) {
  const SimTK::Vec3 com(l.com_distance, 0, 0);
  const SimTK::Vec3 point(point_x, 0, 0);
  // Transverse moments only need to be physical (planar motion about z never uses them).
  const SimTK::Inertia about_origin = SimTK::Inertia(0.1 * l.inertia, l.inertia, l.inertia) +
                                      SimTK::Inertia(com, l.mass) + SimTK::Inertia(point, point_mass);
  const double mass = l.mass + point_mass;
  return SimTK::MassProperties(mass, (l.mass * com + point_mass * point) / mass, about_origin);
}

SimTK::Body::Rigid rotor_body(const ElasticJointParameters& j) {
  return SimTK::Body::Rigid(
      SimTK::MassProperties(1.0, SimTK::Vec3(0), SimTK::Inertia(0.5 * j.motor_inertia, 0.5 * j.motor_inertia, j.motor_inertia)));
}

Vector2 solve(const Matrix2& m, const Vector2& b) {
  const double det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
  return {(m[1][1] * b[0] - m[0][1] * b[1]) / det, (m[0][0] * b[1] - m[1][0] * b[0]) / det};
}

}  // namespace

struct ElasticArmSimulation::Impl {
  ElasticArmParameters p;
  ElasticArmParameters rigid;
  Options options;
  Drive drive;  // declared before the system: the force element points to it
  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter;
  SimTK::GeneralForceSubsystem forces;
  Bodies bodies;
  SimTK::Force::Gravity gravity;
  SimTK::State default_state;
  // The current state. RK4 stages are evaluated on it through the mobilizers' one-coordinate
  // accessors (library functions; State::updQ()/updU() are inline and must not be used here,
  // see cylindrical_arm.cpp). Every stage sets all q and u, which invalidates the cached forces.
  SimTK::State current;
  using Coordinates = std::array<double, 8>;  // [q; θ; q̇; θ̇]

  SimTK::MobilizedBody& mobilizer(std::size_t k) { return k < 2 ? bodies.links[k] : bodies.rotors[k - 2]; }
  const SimTK::MobilizedBody& mobilizer(std::size_t k) const { return k < 2 ? bodies.links[k] : bodies.rotors[k - 2]; }

  void put(SimTK::State& s, const Coordinates& y, double t) const {
    s.setTime(t);
    for (std::size_t k = 0; k < 4; ++k) {
      mobilizer(k).setOneQ(s, 0, y[k]);
      mobilizer(k).setOneU(s, 0, y[k + 4]);
    }
  }

  Coordinates take(const SimTK::State& s) const {
    Coordinates y{};
    for (std::size_t k = 0; k < 4; ++k) {
      y[k] = mobilizer(k).getOneQ(s, 0);
      y[k + 4] = mobilizer(k).getOneU(s, 0);
    }
    return y;
  }

  // dy/dt at (y, t). Pin joints: q̇ = u.
  Coordinates derivative(const Coordinates& y, double t) {
    put(current, y, t);
    system.realize(current, SimTK::Stage::Acceleration);
    Coordinates d{};
    for (std::size_t k = 0; k < 4; ++k) {
      d[k] = y[k + 4];
      d[k + 4] = mobilizer(k).getOneUDot(current, 0);
    }
    return d;
  }

  void rk4_step(double h) {
    const double t = current.getTime();
    const Coordinates y = take(current);
    Coordinates stage{};
    const Coordinates k1 = derivative(y, t);
    for (std::size_t i = 0; i < 8; ++i) stage[i] = y[i] + 0.5 * h * k1[i];
    const Coordinates k2 = derivative(stage, t + 0.5 * h);
    for (std::size_t i = 0; i < 8; ++i) stage[i] = y[i] + 0.5 * h * k2[i];
    const Coordinates k3 = derivative(stage, t + 0.5 * h);
    for (std::size_t i = 0; i < 8; ++i) stage[i] = y[i] + h * k3[i];
    const Coordinates k4 = derivative(stage, t + h);
    for (std::size_t i = 0; i < 8; ++i) stage[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    put(current, stage, t + h);
  }

  Impl(const ElasticArmParameters& plant, const ElasticArmParameters& rigid_model, const Options& o)
      : p(plant), rigid(rigid_model), options(o), matter(system), forces(system) {
    drive.mode = options.inner_loop;
    const SimTK::Body::Rigid upper_body(link_mass(p.links[0], 0.0, 0.0));
    const SimTK::Body::Rigid fore_body(link_mass(p.links[1], p.payload_mass, p.links[1].length));
    SimTK::MobilizedBody::Pin upper(matter.Ground(), SimTK::Transform(), upper_body, SimTK::Transform());
    SimTK::MobilizedBody::Pin fore(upper, SimTK::Transform(SimTK::Vec3(p.links[0].length, 0, 0)), fore_body,
                                   SimTK::Transform());
    SimTK::MobilizedBody::Pin rotor1(matter.Ground(), SimTK::Transform(), rotor_body(p.joints[0]), SimTK::Transform());
    SimTK::MobilizedBody::Pin rotor2(matter.Ground(), SimTK::Transform(), rotor_body(p.joints[1]), SimTK::Transform());
    bodies.links = {upper, fore};
    bodies.rotors = {rotor1, rotor2};
    gravity = SimTK::Force::Gravity(forces, matter, -SimTK::YAxis, options.gravity ? p.gravity : 0.0);
    SimTK::Force::Custom(forces, new Transmission(p, rigid, bodies, options, &drive));
    default_state = system.realizeTopology();
    system.realizeModel(default_state);
    current = default_state;
  }
};

ElasticArmSimulation::ElasticArmSimulation(const ElasticArmParameters& plant, const ElasticArmParameters& rigid_model,
                                           const Options& options) {
  plant.validate();
  try {
    rigid_model.validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("rigid_model.") + e.what());
  }
  if (!(options.step > 0.0) || !std::isfinite(options.step))
    throw std::invalid_argument("step: must be finite and > 0 s, got " + std::to_string(options.step));
  impl_ = std::make_unique<Impl>(plant, rigid_model, options);
  reset(ElasticArmState{}, 0.0);
}

ElasticArmSimulation::~ElasticArmSimulation() = default;

void ElasticArmSimulation::reset(const ElasticArmState& state, double time) {
  const Impl::Coordinates y{state.q[0],     state.q[1],     state.theta[0],     state.theta[1],
                            state.q_dot[0], state.q_dot[1], state.theta_dot[0], state.theta_dot[1]};
  for (std::size_t k = 0; k < 8; ++k)
    if (!std::isfinite(y[k])) throw std::invalid_argument("state: coordinate " + std::to_string(k) + " is not finite");
  impl_->drive.command = {0.0, 0.0};
  impl_->drive.held = {0.0, 0.0};
  impl_->current = impl_->default_state;
  impl_->put(impl_->current, y, time);
  impl_->system.realize(impl_->current, SimTK::Stage::Velocity);
}

void ElasticArmSimulation::set_command(const Vector2& u) {
  for (std::size_t i = 0; i < 2; ++i)
    if (!std::isfinite(u[i])) throw std::invalid_argument("u[" + std::to_string(i) + "]: is not finite");
  impl_->drive.command = u;
}

void ElasticArmSimulation::set_motor_torques(const Vector2& tau) {
  for (std::size_t i = 0; i < 2; ++i)
    if (!std::isfinite(tau[i])) throw std::invalid_argument("torques[" + std::to_string(i) + "]: is not finite");
  impl_->drive.held = tau;
}

void ElasticArmSimulation::advance(double dt) {
  if (!(dt > 0.0) || !std::isfinite(dt)) throw std::invalid_argument("dt: must be finite and > 0, got " + std::to_string(dt));
  Impl& m = *impl_;
  const double target = time() + dt;
  if (m.options.inner_loop == InnerLoop::Sampled) {
    const ElasticArmState s = state();
    m.drive.held = linearizing_torque(m.rigid, s.theta, s.theta_dot, m.drive.command);
  }
  const int n = std::max(1, static_cast<int>(std::ceil(dt / m.options.step * (1.0 - 1e-12))));
  for (int k = 0; k < n; ++k) m.rk4_step(dt / n);
  m.current.setTime(target);
}

double ElasticArmSimulation::time() const { return impl_->current.getTime(); }

ElasticArmState ElasticArmSimulation::state() const {
  const Impl::Coordinates y = impl_->take(impl_->current);
  ElasticArmState s;
  s.q = {y[0], y[1]};
  s.theta = {y[2], y[3]};
  s.q_dot = {y[4], y[5]};
  s.theta_dot = {y[6], y[7]};
  return s;
}

Vector2 ElasticArmSimulation::motor_torques() const {
  impl_->system.realize(impl_->current, SimTK::Stage::Dynamics);
  return impl_->drive.applied;
}

double ElasticArmSimulation::energy() const {
  impl_->system.realize(impl_->current, SimTK::Stage::Dynamics);
  return impl_->system.calcEnergy(impl_->current);
}

ElasticArmRest ElasticArmSimulation::rest(const Vector2& q) const {
  const Impl& m = *impl_;
  for (std::size_t i = 0; i < 2; ++i)
    if (!std::isfinite(q[i])) throw std::invalid_argument("q[" + std::to_string(i) + "]: is not finite");
  SimTK::State s = m.default_state;
  m.put(s, {q[0], q[1], 0, 0, 0, 0, 0, 0}, 0.0);
  m.system.realize(s, SimTK::Stage::Dynamics);
  SimTK::Vector generalized;
  m.matter.multiplyBySystemJacobianTranspose(s, m.gravity.getBodyForces(s), generalized);
  ElasticArmRest r;
  r.state.q = q;
  for (std::size_t i = 0; i < 2; ++i) {
    r.torque[i] = -generalized[m.bodies.links[i].getFirstUIndex(s)];  // τ_G = −(generalised gravity force)
    r.state.theta[i] = q[i] + r.torque[i] / m.p.joints[i].stiffness;
  }
  const Vector2 g_hat = gravity_torque(m.rigid, r.state.theta);
  r.command = solve(rigid_mass_matrix(m.rigid, r.state.theta), {r.torque[0] - g_hat[0], r.torque[1] - g_hat[1]});
  return r;
}

const ElasticArmParameters& ElasticArmSimulation::plant() const { return impl_->p; }
const ElasticArmParameters& ElasticArmSimulation::rigid_model() const { return impl_->rigid; }
const ElasticArmSimulation::Options& ElasticArmSimulation::options() const { return impl_->options; }

}  // namespace fdtune::models
