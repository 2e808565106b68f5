// Simbody translation unit: compiled as C++17 (see models/CMakeLists.txt). No Eigen here.
//
// Frames (ground z up, gravity along −z). The turret turns about ground z by q1. The shoulder
// and elbow axes are the turret's −y axis: the shoulder joint frame is rotated by +π/2 about x
// (its z axis is the turret's −y), so that the upper arm, which extends along its own −y,
// points to [r; h] = [sin q2; −cos q2] and the forearm, along its own +y, to
// [−sin(q2+q3); cos(q2+q3)] (eq. 2). Each rotor turns about the same axis as its link, on the
// body that carries the motor's stator (ground, turret, upper arm).
#include "fdtune/models/cylindrical_arm.h"

#include "compiled_arm.h"

#include <Simbody.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace fdtune::models {
namespace {

struct Bodies {
  std::array<SimTK::MobilizedBody, 3> links;
  std::array<SimTK::MobilizedBody, 3> rotors;
};

// Strain-wave gear with kinematic error; potential ½Kδ², dissipation ½Dδ̇², motor friction ½b·v̇².
class Transmission : public SimTK::Force::Custom::Implementation {
 public:
  Transmission(const CylindricalArmParameters& p, const Bodies& bodies, bool damping)
      : p_(p), bodies_(bodies), damping_(damping) {}

  void calcForce(const SimTK::State& s, SimTK::Vector_<SimTK::SpatialVec>&, SimTK::Vector_<SimTK::Vec3>&,
                 SimTK::Vector& mobility_forces) const override {
    for (std::size_t i = 0; i < 3; ++i) {
      const ArmJointParameters& j = p_.joints[i];
      const double q = bodies_.links[i].getOneQ(s, 0);
      const double v = bodies_.rotors[i].getOneQ(s, 0);
      const double slope = 1.0 + kinematic_error_slope(j, v);
      const double delta = (v + kinematic_error(j, v)) / j.gear_ratio - q;
      double tau = j.stiffness * delta;
      double friction = 0.0;
      if (damping_) {
        const double q_dot = bodies_.links[i].getOneU(s, 0);
        const double v_dot = bodies_.rotors[i].getOneU(s, 0);
        tau += j.damping * (slope * v_dot / j.gear_ratio - q_dot);
        friction = j.motor_friction * v_dot;
      }
      bodies_.links[i].applyOneMobilityForce(s, 0, tau, mobility_forces);
      bodies_.rotors[i].applyOneMobilityForce(s, 0, -tau * slope / j.gear_ratio - friction, mobility_forces);
    }
  }

  SimTK::Real calcPotentialEnergy(const SimTK::State& s) const override {
    double energy = 0.0;
    for (std::size_t i = 0; i < 3; ++i) {
      const ArmJointParameters& j = p_.joints[i];
      const double q = bodies_.links[i].getOneQ(s, 0);
      const double v = bodies_.rotors[i].getOneQ(s, 0);
      const double delta = (v + kinematic_error(j, v)) / j.gear_ratio - q;
      energy += 0.5 * j.stiffness * delta * delta;
    }
    return energy;
  }

  bool dependsOnlyOnPositions() const override { return !damping_; }

 private:
  CylindricalArmParameters p_;
  Bodies bodies_;
  bool damping_;
};

// Inertia about the body origin of a link whose COM is at `com` with principal moments
// (across, along, axis) on the body's (x, y, z) axes.
SimTK::MassProperties link_mass(const ArmLinkParameters& l, const SimTK::Vec3& com, double point_mass,
                                const SimTK::Vec3& point) {
  SimTK::Inertia about_origin = SimTK::Inertia(l.inertia_across, l.inertia_along, l.inertia_axis) +
                                SimTK::Inertia(com, l.mass) + SimTK::Inertia(point, point_mass);
  const double mass = l.mass + point_mass;
  const SimTK::Vec3 c = (l.mass * com + point_mass * point) / mass;
  return SimTK::MassProperties(mass, c, about_origin);
}

SimTK::Body::Rigid rotor_body(const ArmJointParameters& j) {
  return SimTK::Body::Rigid(SimTK::MassProperties(
      j.rotor_mass, SimTK::Vec3(0), SimTK::Inertia(0.5 * j.rotor_inertia, 0.5 * j.rotor_inertia, j.rotor_inertia)));
}

double gear_delta(const ArmJointParameters& j, double q, double v) {
  return (v + kinematic_error(j, v)) / j.gear_ratio - q;
}

// Rest state at link angles q given the generalised gravity forces g on the links (either path).
ArmState rest_state(const CylindricalArmParameters& p, const std::array<double, 3>& q, const std::array<double, 3>& g,
                    std::array<double, 3>* holding_torques) {
  ArmState a;
  a.q = q;
  for (std::size_t i = 0; i < 3; ++i) {
    const ArmJointParameters& j = p.joints[i];
    const double delta = -g[i] / j.stiffness;  // K·δ + g = 0
    // Solve v + ε(v) = R (q + δ) by Newton (v ↦ v + ε(v) is increasing: Σ|a|·order < 1).
    const double target = j.gear_ratio * (q[i] + delta);
    double v = target;
    for (int it = 0; it < 50; ++it) {
      const double step = (v + kinematic_error(j, v) - target) / (1.0 + kinematic_error_slope(j, v));
      v -= step;
      if (std::abs(step) <= 1e-15 * std::max(1.0, std::abs(v))) break;
    }
    a.v[i] = v;
    if (holding_torques) (*holding_torques)[i] = j.stiffness * delta * (1.0 + kinematic_error_slope(j, v)) / j.gear_ratio;
  }
  return a;
}

}  // namespace

struct CylindricalArmSimulation::Impl {
  CylindricalArmParameters p;
  Options options;
  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter;
  SimTK::GeneralForceSubsystem forces;
  Bodies bodies;
  SimTK::Force::Gravity gravity;
  std::array<SimTK::Force::MobilityConstantForce, 3> motors;
  SimTK::State default_state;
  std::unique_ptr<SimTK::RungeKuttaMersonIntegrator> integrator;
  // Fixed-step mode: the current state (no integrator object). The RK4 stages are evaluated on
  // `fixed` itself through the mobilizers' one-coordinate accessors, which live in the Simbody
  // library (State::updQ()/updU() are inline in the installed headers and, compiled here, crash
  // on the library's State layout).
  SimTK::State fixed;
  // Options::dynamics == Compiled: the whole simulation runs here and the Simbody system is empty.
  std::unique_ptr<CompiledArm> compiled;
  using Coordinates = std::array<double, 12>;  // [q links; v rotors; q̇; v̇]

  bool is_fixed() const { return options.fixed_step > 0.0; }

  SimTK::MobilizedBody& mobilizer(std::size_t k) { return k < 3 ? bodies.links[k] : bodies.rotors[k - 3]; }

  void put(const Coordinates& y, double t) {
    fixed.setTime(t);
    for (std::size_t k = 0; k < 6; ++k) {
      mobilizer(k).setOneQ(fixed, 0, y[k]);
      mobilizer(k).setOneU(fixed, 0, y[k + 6]);
    }
  }

  Coordinates take() {
    Coordinates y{};
    for (std::size_t k = 0; k < 6; ++k) {
      y[k] = mobilizer(k).getOneQ(fixed, 0);
      y[k + 6] = mobilizer(k).getOneU(fixed, 0);
    }
    return y;
  }

  // dy/dt at (y, t) with the motor torques as set on `fixed`. Pin joints: q̇ = u.
  Coordinates derivative(const Coordinates& y, double t) {
    put(y, t);
    system.realize(fixed, SimTK::Stage::Acceleration);
    Coordinates d{};
    for (std::size_t k = 0; k < 6; ++k) {
      d[k] = y[k + 6];
      d[k + 6] = mobilizer(k).getOneUDot(fixed, 0);
    }
    return d;
  }

  // One classical RK4 step of length h on `fixed`.
  void rk4_step(double h) {
    const double t = fixed.getTime();
    const Coordinates y = take();
    Coordinates stage{};
    const Coordinates k1 = derivative(y, t);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + 0.5 * h * k1[i];
    const Coordinates k2 = derivative(stage, t + 0.5 * h);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + 0.5 * h * k2[i];
    const Coordinates k3 = derivative(stage, t + 0.5 * h);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + h * k3[i];
    const Coordinates k4 = derivative(stage, t + h);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    put(stage, t + h);
  }

  Impl(const CylindricalArmParameters& params, const Options& o) : p(params), options(o), matter(system), forces(system) {
    if (options.dynamics == Dynamics::Compiled) {
      compiled = std::make_unique<CompiledArm>(p, options.gravity, options.damping, options.fixed_step);
      return;
    }
    const SimTK::Transform shoulder(SimTK::Rotation(SimTK::Pi / 2, SimTK::XAxis), SimTK::Vec3(0, 0, p.l1));
    const SimTK::Transform elbow(SimTK::Vec3(0, -p.l2, 0));
    const SimTK::Body::Rigid turret_body(link_mass(p.links[0], SimTK::Vec3(0, 0, 0.5 * p.l1), 0.0, SimTK::Vec3(0)));
    const SimTK::Body::Rigid upper_body(
        link_mass(p.links[1], SimTK::Vec3(0, -p.links[1].com_distance, 0), 0.0, SimTK::Vec3(0)));
    const SimTK::Body::Rigid fore_body(
        link_mass(p.links[2], SimTK::Vec3(0, p.links[2].com_distance, 0), p.tool_mass, SimTK::Vec3(0, p.l3, 0)));

    SimTK::MobilizedBody::Pin turret(matter.Ground(), SimTK::Transform(), turret_body, SimTK::Transform());
    SimTK::MobilizedBody::Pin rotor1(matter.Ground(), SimTK::Transform(), rotor_body(p.joints[0]), SimTK::Transform());
    SimTK::MobilizedBody::Pin upper(turret, shoulder, upper_body, SimTK::Transform());
    SimTK::MobilizedBody::Pin rotor2(turret, shoulder, rotor_body(p.joints[1]), SimTK::Transform());
    SimTK::MobilizedBody::Pin fore(upper, elbow, fore_body, SimTK::Transform());
    SimTK::MobilizedBody::Pin rotor3(upper, elbow, rotor_body(p.joints[2]), SimTK::Transform());
    bodies.links = {turret, upper, fore};
    bodies.rotors = {rotor1, rotor2, rotor3};

    gravity = SimTK::Force::Gravity(forces, matter, -SimTK::ZAxis, options.gravity ? p.gravity : 0.0);
    SimTK::Force::Custom(forces, new Transmission(p, bodies, options.damping));
    for (std::size_t i = 0; i < 3; ++i) motors[i] = SimTK::Force::MobilityConstantForce(forces, bodies.rotors[i], 0, 0.0);
    default_state = system.realizeTopology();
    system.realizeModel(default_state);
  }

  SimTK::State make_state(const ArmState& a, double time) const {
    SimTK::State s = default_state;
    s.setTime(time);
    for (std::size_t i = 0; i < 3; ++i) {
      bodies.links[i].setOneQ(s, 0, a.q[i]);
      bodies.rotors[i].setOneQ(s, 0, a.v[i]);
      bodies.links[i].setOneU(s, 0, a.q_dot[i]);
      bodies.rotors[i].setOneU(s, 0, a.v_dot[i]);
      motors[i].setForce(s, 0.0);
    }
    system.realize(s, SimTK::Stage::Velocity);
    return s;
  }

  const SimTK::State& current() const { return is_fixed() ? fixed : integrator->getState(); }
};

CylindricalArmSimulation::CylindricalArmSimulation(const CylindricalArmParameters& parameters, const Options& options) {
  parameters.validate();
  if (!(options.accuracy > 0.0 && options.accuracy < 1.0))
    throw std::invalid_argument("accuracy: must be in (0, 1), got " + std::to_string(options.accuracy));
  if (!(options.fixed_step >= 0.0) || !std::isfinite(options.fixed_step))
    throw std::invalid_argument("fixed_step: must be finite and ≥ 0 s, got " + std::to_string(options.fixed_step));
  if (options.dynamics != Dynamics::Simbody && options.dynamics != Dynamics::Compiled)
    throw std::invalid_argument("dynamics: unknown value " + std::to_string(static_cast<int>(options.dynamics)));
  if (options.dynamics == Dynamics::Compiled && options.fixed_step == 0.0)
    throw std::invalid_argument("fixed_step: the compiled dynamics integrate with fixed-step RK4, set fixed_step > 0 s");
  impl_ = std::make_unique<Impl>(parameters, options);
  ArmState rest;
  reset(rest, 0.0);
}

CylindricalArmSimulation::~CylindricalArmSimulation() = default;

void CylindricalArmSimulation::reset(const ArmState& state, double time) {
  if (impl_->compiled) {
    impl_->compiled->reset(state, time);
    return;
  }
  if (impl_->is_fixed()) {
    impl_->fixed = impl_->make_state(state, time);
    return;
  }
  impl_->integrator = std::make_unique<SimTK::RungeKuttaMersonIntegrator>(impl_->system);
  impl_->integrator->setAccuracy(impl_->options.accuracy);
  impl_->integrator->setAllowInterpolation(false);
  impl_->integrator->initialize(impl_->make_state(state, time));
}

void CylindricalArmSimulation::set_motor_torques(const std::array<double, 3>& torques) {
  for (std::size_t i = 0; i < 3; ++i)
    if (!std::isfinite(torques[i]))
      throw std::invalid_argument("torques[" + std::to_string(i) + "]: is not finite");
  if (impl_->compiled) {
    impl_->compiled->set_motor_torques(torques);
    return;
  }
  if (impl_->is_fixed()) {
    for (std::size_t i = 0; i < 3; ++i) impl_->motors[i].setForce(impl_->fixed, torques[i]);
    return;
  }
  SimTK::State& s = impl_->integrator->updAdvancedState();
  for (std::size_t i = 0; i < 3; ++i) impl_->motors[i].setForce(s, torques[i]);
  impl_->integrator->reinitialize(SimTK::Stage::Dynamics, false);
}

void CylindricalArmSimulation::advance(double dt) {
  if (!(dt > 0.0) || !std::isfinite(dt)) throw std::invalid_argument("dt: must be finite and > 0, got " + std::to_string(dt));
  if (impl_->compiled) {
    impl_->compiled->advance(dt);
    return;
  }
  const double target = time() + dt;
  if (impl_->is_fixed()) {
    const double steps = std::ceil(dt / impl_->options.fixed_step * (1.0 - 1e-12));
    const int n = std::max(1, static_cast<int>(steps));
    for (int k = 0; k < n; ++k) impl_->rk4_step(dt / n);
    impl_->fixed.setTime(target);
    return;
  }
  while (time() < target) {
    const SimTK::Integrator::SuccessfulStepStatus status = impl_->integrator->stepTo(target);
    if (status == SimTK::Integrator::EndOfSimulation)
      throw std::runtime_error("cylindrical arm: integration failed at t = " + std::to_string(time()) + " s: " +
                               impl_->integrator->getTerminationReasonString(impl_->integrator->getTerminationReason()));
  }
}

double CylindricalArmSimulation::time() const {
  return impl_->compiled ? impl_->compiled->time() : impl_->current().getTime();
}

ArmState CylindricalArmSimulation::state() const {
  if (impl_->compiled) return impl_->compiled->state();
  const SimTK::State& s = impl_->current();
  ArmState a;
  for (std::size_t i = 0; i < 3; ++i) {
    a.q[i] = impl_->bodies.links[i].getOneQ(s, 0);
    a.v[i] = impl_->bodies.rotors[i].getOneQ(s, 0);
    a.q_dot[i] = impl_->bodies.links[i].getOneU(s, 0);
    a.v_dot[i] = impl_->bodies.rotors[i].getOneU(s, 0);
  }
  return a;
}

double CylindricalArmSimulation::energy() const {
  if (impl_->compiled) return impl_->compiled->energy();
  const SimTK::State& s = impl_->current();
  impl_->system.realize(s, SimTK::Stage::Dynamics);
  return impl_->system.calcEnergy(s);
}

std::array<double, 3> CylindricalArmSimulation::tool_position() const {
  if (impl_->compiled) return impl_->compiled->tool_position();
  const SimTK::State& s = impl_->current();
  impl_->system.realize(s, SimTK::Stage::Position);
  const SimTK::Vec3 tool = impl_->bodies.links[2].findStationLocationInGround(s, SimTK::Vec3(0, impl_->p.l3, 0));
  const SimTK::Vec3 radial = impl_->bodies.links[0].getBodyRotation(s).x();
  return {SimTK::dot(tool, radial), std::atan2(radial[1], radial[0]), tool[2]};
}

std::array<double, 6> CylindricalArmSimulation::accelerations() const {
  if (impl_->compiled) return impl_->compiled->accelerations();
  const SimTK::State& s = impl_->current();
  impl_->system.realize(s, SimTK::Stage::Acceleration);
  std::array<double, 6> a{};
  for (std::size_t i = 0; i < 3; ++i) {
    a[i] = impl_->bodies.links[i].getOneUDot(s, 0);
    a[3 + i] = impl_->bodies.rotors[i].getOneUDot(s, 0);
  }
  return a;
}

std::array<double, 3> CylindricalArmSimulation::gear_deflection() const {
  const ArmState a = state();
  std::array<double, 3> d{};
  for (std::size_t i = 0; i < 3; ++i) d[i] = gear_delta(impl_->p.joints[i], a.q[i], a.v[i]);
  return d;
}

ArmState CylindricalArmSimulation::equilibrium(const std::array<double, 3>& q,
                                               std::array<double, 3>* holding_torques) const {
  if (impl_->compiled) return rest_state(impl_->p, q, impl_->compiled->link_gravity_forces(q), holding_torques);
  ArmState a;
  a.q = q;
  for (std::size_t i = 0; i < 3; ++i) a.v[i] = impl_->p.joints[i].gear_ratio * q[i];
  SimTK::State s = impl_->make_state(a, 0.0);
  impl_->system.realize(s, SimTK::Stage::Dynamics);
  SimTK::Vector generalized;
  impl_->matter.multiplyBySystemJacobianTranspose(s, impl_->gravity.getBodyForces(s), generalized);
  std::array<double, 3> g{};
  for (std::size_t i = 0; i < 3; ++i) g[i] = generalized[impl_->bodies.links[i].getFirstUIndex(s)];
  return rest_state(impl_->p, q, g, holding_torques);
}

const CylindricalArmParameters& CylindricalArmSimulation::parameters() const { return impl_->p; }

}  // namespace fdtune::models
