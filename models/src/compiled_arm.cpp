// Compiled dynamics of the cylindrical arm (plain C++20 + Eigen, no Simbody).
//
// The six bodies of the Simbody model (cylindrical_arm.cpp) form a tree of pin joints: turret and
// rotor 1 on the ground, upper arm and rotor 2 on the turret (shoulder frame), forearm and rotor 3
// on the upper arm (elbow frame). Each child's body frame is its joint frame turned by the joint
// angle about the joint frame's z axis (Simbody's Pin with identity X_BM).
//
// Spatial algebra in ground coordinates, about the ground origin (Featherstone's notation):
// motion m = [ω; v_O], force f = [n_O; f]. For body j with axis a_j through o_j the joint motion
// subspace is S_j = [a_j; o_j × a_j]. The mass matrix comes from the composite-rigid-body
// algorithm (M_ij = S_iᵀ I^c_j S_j, i an ancestor of j, composite inertias simply summed because
// all are expressed in the same frame), the bias forces (Coriolis, centrifugal, gravity) from
// recursive Newton-Euler with q̈ = 0 and a_0 = −g, and M ü = Q − C is solved by a 6×6 Cholesky.
// Generalised coordinates are ordered [q1 q2 q3 v1 v2 v3], u = q̇ (pin joints).
#include "compiled_arm.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cmath>
#include <numbers>

namespace fdtune::models {
namespace {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Coordinates = std::array<double, 12>;  // [q (6); u (6)]

constexpr int kBodies = 6;

Mat3 skew(const Vec3& x) {
  Mat3 s;
  s << 0.0, -x.z(), x.y(), x.z(), 0.0, -x.x(), -x.y(), x.x(), 0.0;
  return s;
}

// Inertia of a point mass at p about the origin.
Mat3 point_inertia(const Vec3& p, double m) { return m * (p.squaredNorm() * Mat3::Identity() - p * p.transpose()); }

// m1 ×m m2 (motion cross product).
Vec6 cross_motion(const Vec6& a, const Vec6& b) {
  Vec6 r;
  r.head<3>() = a.head<3>().cross(b.head<3>());
  r.tail<3>() = a.tail<3>().cross(b.head<3>()) + a.head<3>().cross(b.tail<3>());
  return r;
}

// m ×f f (force cross product).
Vec6 cross_force(const Vec6& m, const Vec6& f) {
  Vec6 r;
  r.head<3>() = m.head<3>().cross(f.head<3>()) + m.tail<3>().cross(f.tail<3>());
  r.tail<3>() = m.head<3>().cross(f.tail<3>());
  return r;
}

struct Body {
  int parent = -1;     // index into the body list (topological order), −1 = ground
  int coordinate = 0;  // index into [q1 q2 q3 v1 v2 v3]
  Mat3 parent_rotation = Mat3::Identity();  // joint frame F in the parent body
  Vec3 parent_offset = Vec3::Zero();
  double mass = 0.0;
  Vec3 com = Vec3::Zero();          // body frame
  Mat3 central = Mat3::Zero();      // inertia about the COM, body axes
};

// Link with principal moments (across, along, axis) on the body's (x, y, z) axes about its COM,
// plus an optional point mass: total mass, COM and central inertia (as link_mass() in the Simbody TU).
void set_link_mass(Body& b, const ArmLinkParameters& l, const Vec3& com, double point_mass, const Vec3& point) {
  const Mat3 about_origin = Vec3(l.inertia_across, l.inertia_along, l.inertia_axis).asDiagonal().toDenseMatrix() +
                            point_inertia(com, l.mass) + point_inertia(point, point_mass);
  b.mass = l.mass + point_mass;
  b.com = (l.mass * com + point_mass * point) / b.mass;
  b.central = about_origin - point_inertia(b.com, b.mass);
}

void set_rotor_mass(Body& b, const ArmJointParameters& j) {
  b.mass = j.rotor_mass;
  b.com = Vec3::Zero();
  b.central = Vec3(0.5 * j.rotor_inertia, 0.5 * j.rotor_inertia, j.rotor_inertia).asDiagonal();
}

// ε(v) and 1 + ε'(v) in one pass over the harmonics.
void gear_error(const ArmJointParameters& j, double v, double& eps, double& slope) {
  eps = 0.0;
  slope = 1.0;
  for (const KinematicErrorHarmonic& h : j.kinematic_error) {
    const double phase = h.order * v + h.phase;
    eps += h.amplitude * std::sin(phase);
    slope += h.amplitude * h.order * std::cos(phase);
  }
}

// Body poses, joint subspaces and spatial inertias at the coordinates q (6).
struct Kinematics {
  std::array<Mat3, kBodies> rotation;
  std::array<Vec3, kBodies> origin;
  std::array<Vec6, kBodies> subspace;  // S_j
  std::array<Mat6, kBodies> inertia;   // about the ground origin, ground axes
};

}  // namespace

struct CompiledArm::Impl {
  CylindricalArmParameters p;
  bool gravity_on;
  bool damping;
  double fixed_step;
  std::array<Body, kBodies> bodies;
  Coordinates y{};
  double t = 0.0;
  std::array<double, 3> torques{};

  Impl(const CylindricalArmParameters& params, bool gravity, bool damp, double step)
      : p(params), gravity_on(gravity), damping(damp), fixed_step(step) {
    const Mat3 shoulder_rotation = Eigen::AngleAxisd(std::numbers::pi / 2, Vec3::UnitX()).toRotationMatrix();
    const Vec3 shoulder_offset(0, 0, p.l1);
    const Vec3 elbow_offset(0, -p.l2, 0);
    // Topological order: turret, rotor 1, upper arm, rotor 2, forearm, rotor 3.
    Body& turret = bodies[0];
    turret.parent = -1;
    turret.coordinate = 0;
    set_link_mass(turret, p.links[0], Vec3(0, 0, 0.5 * p.l1), 0.0, Vec3::Zero());
    Body& rotor1 = bodies[1];
    rotor1.parent = -1;
    rotor1.coordinate = 3;
    set_rotor_mass(rotor1, p.joints[0]);
    Body& upper = bodies[2];
    upper.parent = 0;
    upper.coordinate = 1;
    upper.parent_rotation = shoulder_rotation;
    upper.parent_offset = shoulder_offset;
    set_link_mass(upper, p.links[1], Vec3(0, -p.links[1].com_distance, 0), 0.0, Vec3::Zero());
    Body& rotor2 = bodies[3];
    rotor2.parent = 0;
    rotor2.coordinate = 4;
    rotor2.parent_rotation = shoulder_rotation;
    rotor2.parent_offset = shoulder_offset;
    set_rotor_mass(rotor2, p.joints[1]);
    Body& fore = bodies[4];
    fore.parent = 2;
    fore.coordinate = 2;
    fore.parent_offset = elbow_offset;
    set_link_mass(fore, p.links[2], Vec3(0, p.links[2].com_distance, 0), p.tool_mass, Vec3(0, p.l3, 0));
    Body& rotor3 = bodies[5];
    rotor3.parent = 2;
    rotor3.coordinate = 5;
    rotor3.parent_offset = elbow_offset;
    set_rotor_mass(rotor3, p.joints[2]);
  }

  double gravity() const { return gravity_on ? p.gravity : 0.0; }

  void kinematics(const double* q, Kinematics& k) const {
    for (int j = 0; j < kBodies; ++j) {
      const Body& b = bodies[static_cast<std::size_t>(j)];
      const auto J = static_cast<std::size_t>(j);
      const double angle = q[b.coordinate];
      const double c = std::cos(angle), s = std::sin(angle);
      Mat3 rz;
      rz << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
      Mat3 frame;  // joint frame F in ground
      if (b.parent < 0) {
        frame = b.parent_rotation;
        k.origin[J] = b.parent_offset;
      } else {
        const auto P = static_cast<std::size_t>(b.parent);
        frame = k.rotation[P] * b.parent_rotation;
        k.origin[J] = k.origin[P] + k.rotation[P] * b.parent_offset;
      }
      k.rotation[J] = frame * rz;
      const Vec3 axis = frame.col(2);
      k.subspace[J].head<3>() = axis;
      k.subspace[J].tail<3>() = k.origin[J].cross(axis);
      const Vec3 com = k.origin[J] + k.rotation[J] * b.com;
      const Mat3 cx = skew(com);
      Mat6& I = k.inertia[J];
      I.topLeftCorner<3, 3>() = k.rotation[J] * b.central * k.rotation[J].transpose() - b.mass * cx * cx;
      I.topRightCorner<3, 3>() = b.mass * cx;
      I.bottomLeftCorner<3, 3>() = -b.mass * cx;
      I.bottomRightCorner<3, 3>() = b.mass * Mat3::Identity();
    }
  }

  // Recursive Newton-Euler: the generalised forces that give accelerations u_dot at velocities u
  // (both 6, may be null = zero) with gravity g (m/s², along −z).
  Vec6 inverse_dynamics(const Kinematics& k, const double* u, const double* u_dot, double g) const {
    std::array<Vec6, kBodies> v, f;
    for (int j = 0; j < kBodies; ++j) {
      const Body& b = bodies[static_cast<std::size_t>(j)];
      const auto J = static_cast<std::size_t>(j);
      Vec6 v_parent = Vec6::Zero(), a_parent = Vec6::Zero();
      a_parent[5] = g;  // a_0 = −gravity
      if (b.parent >= 0) {
        v_parent = v[static_cast<std::size_t>(b.parent)];
        a_parent = f[static_cast<std::size_t>(b.parent)];  // f holds the accelerations until the backward pass
      }
      const Vec6 joint_velocity = k.subspace[J] * (u ? u[b.coordinate] : 0.0);
      v[J] = v_parent + joint_velocity;
      Vec6 a = a_parent + cross_motion(v[J], joint_velocity);
      if (u_dot) a += k.subspace[J] * u_dot[b.coordinate];
      f[J] = a;
    }
    // All accelerations are known: replace them by the bodies' net forces f = I a + v ×f I v.
    for (int j = kBodies - 1; j >= 0; --j) {
      const auto J = static_cast<std::size_t>(j);
      f[J] = k.inertia[J] * f[J] + cross_force(v[J], k.inertia[J] * v[J]);
    }
    Vec6 tau;
    for (int j = kBodies - 1; j >= 0; --j) {
      const Body& b = bodies[static_cast<std::size_t>(j)];
      const auto J = static_cast<std::size_t>(j);
      tau[b.coordinate] = k.subspace[J].dot(f[J]);
      if (b.parent >= 0) f[static_cast<std::size_t>(b.parent)] += f[J];
    }
    return tau;
  }

  Mat6 mass_matrix(const Kinematics& k) const {
    std::array<Mat6, kBodies> composite = k.inertia;
    for (int j = kBodies - 1; j >= 0; --j) {
      const int parent = bodies[static_cast<std::size_t>(j)].parent;
      if (parent >= 0) composite[static_cast<std::size_t>(parent)] += composite[static_cast<std::size_t>(j)];
    }
    Mat6 m = Mat6::Zero();
    for (int j = 0; j < kBodies; ++j) {
      const auto J = static_cast<std::size_t>(j);
      const Vec6 force = composite[J] * k.subspace[J];
      const int cj = bodies[J].coordinate;
      m(cj, cj) = k.subspace[J].dot(force);
      for (int i = bodies[J].parent; i >= 0; i = bodies[static_cast<std::size_t>(i)].parent) {
        const auto I = static_cast<std::size_t>(i);
        const int ci = bodies[I].coordinate;
        m(ci, cj) = m(cj, ci) = k.subspace[I].dot(force);
      }
    }
    return m;
  }

  // Applied generalised forces: transmission, motor friction and motor torques.
  Vec6 applied(const double* q, const double* u) const {
    Vec6 force;
    for (std::size_t i = 0; i < 3; ++i) {
      const ArmJointParameters& j = p.joints[i];
      double eps = 0.0, slope = 1.0;
      gear_error(j, q[3 + i], eps, slope);
      const double delta = (q[3 + i] + eps) / j.gear_ratio - q[i];
      double tau = j.stiffness * delta;
      double friction = 0.0;
      if (damping) {
        tau += j.damping * (slope * u[3 + i] / j.gear_ratio - u[i]);
        friction = j.motor_friction * u[3 + i];
      }
      force[static_cast<Eigen::Index>(i)] = tau;
      force[static_cast<Eigen::Index>(3 + i)] = -tau * slope / j.gear_ratio - friction + torques[i];
    }
    return force;
  }

  Vec6 accelerations(const Coordinates& c) const {
    Kinematics k;
    kinematics(c.data(), k);
    const Vec6 rhs = applied(c.data(), c.data() + 6) - inverse_dynamics(k, c.data() + 6, nullptr, gravity());
    return mass_matrix(k).llt().solve(rhs);
  }

  Coordinates derivative(const Coordinates& c) const {
    const Vec6 a = accelerations(c);
    Coordinates d{};
    for (std::size_t i = 0; i < 6; ++i) {
      d[i] = c[i + 6];
      d[i + 6] = a[static_cast<Eigen::Index>(i)];
    }
    return d;
  }

  // One classical RK4 step of length h (the same stage arithmetic as the Simbody path).
  void rk4_step(double h) {
    Coordinates stage{};
    const Coordinates k1 = derivative(y);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + 0.5 * h * k1[i];
    const Coordinates k2 = derivative(stage);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + 0.5 * h * k2[i];
    const Coordinates k3 = derivative(stage);
    for (std::size_t i = 0; i < 12; ++i) stage[i] = y[i] + h * k3[i];
    const Coordinates k4 = derivative(stage);
    for (std::size_t i = 0; i < 12; ++i) y[i] = y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    t += h;
  }
};

CompiledArm::CompiledArm(const CylindricalArmParameters& parameters, bool gravity, bool damping, double fixed_step)
    : impl_(std::make_unique<Impl>(parameters, gravity, damping, fixed_step)) {}

CompiledArm::~CompiledArm() = default;

void CompiledArm::reset(const ArmState& s, double time) {
  for (std::size_t i = 0; i < 3; ++i) {
    impl_->y[i] = s.q[i];
    impl_->y[3 + i] = s.v[i];
    impl_->y[6 + i] = s.q_dot[i];
    impl_->y[9 + i] = s.v_dot[i];
  }
  impl_->t = time;
  impl_->torques = {};
}

void CompiledArm::set_motor_torques(const std::array<double, 3>& torques) { impl_->torques = torques; }

void CompiledArm::advance(double dt) {
  const double target = impl_->t + dt;
  const double steps = std::ceil(dt / impl_->fixed_step * (1.0 - 1e-12));
  const int n = std::max(1, static_cast<int>(steps));
  for (int k = 0; k < n; ++k) impl_->rk4_step(dt / n);
  impl_->t = target;
}

double CompiledArm::time() const { return impl_->t; }

ArmState CompiledArm::state() const {
  ArmState s;
  for (std::size_t i = 0; i < 3; ++i) {
    s.q[i] = impl_->y[i];
    s.v[i] = impl_->y[3 + i];
    s.q_dot[i] = impl_->y[6 + i];
    s.v_dot[i] = impl_->y[9 + i];
  }
  return s;
}

double CompiledArm::energy() const {
  Kinematics k;
  impl_->kinematics(impl_->y.data(), k);
  std::array<Vec6, kBodies> v;
  double kinetic = 0.0, potential = 0.0;
  for (int j = 0; j < kBodies; ++j) {
    const Body& b = impl_->bodies[static_cast<std::size_t>(j)];
    const auto J = static_cast<std::size_t>(j);
    v[J] = k.subspace[J] * impl_->y[6 + static_cast<std::size_t>(b.coordinate)];
    if (b.parent >= 0) v[J] += v[static_cast<std::size_t>(b.parent)];
    kinetic += 0.5 * v[J].dot(k.inertia[J] * v[J]);
    potential += b.mass * impl_->gravity() * (k.origin[J] + k.rotation[J] * b.com).z();
  }
  for (std::size_t i = 0; i < 3; ++i) {
    const ArmJointParameters& j = impl_->p.joints[i];
    double eps = 0.0, slope = 1.0;
    gear_error(j, impl_->y[3 + i], eps, slope);
    const double delta = (impl_->y[3 + i] + eps) / j.gear_ratio - impl_->y[i];
    potential += 0.5 * j.stiffness * delta * delta;
  }
  return kinetic + potential;
}

std::array<double, 3> CompiledArm::tool_position() const {
  Kinematics k;
  impl_->kinematics(impl_->y.data(), k);
  const Vec3 tool = k.origin[4] + k.rotation[4] * Vec3(0, impl_->p.l3, 0);
  const Vec3 radial = k.rotation[0].col(0);
  return {tool.dot(radial), std::atan2(radial.y(), radial.x()), tool.z()};
}

std::array<double, 6> CompiledArm::accelerations() const {
  const Vec6 a = impl_->accelerations(impl_->y);
  return {a[0], a[1], a[2], a[3], a[4], a[5]};
}

std::array<double, 3> CompiledArm::link_gravity_forces(const std::array<double, 3>& q) const {
  const double coordinates[6] = {q[0], q[1], q[2], 0.0, 0.0, 0.0};
  Kinematics k;
  impl_->kinematics(coordinates, k);
  const Vec6 tau = impl_->inverse_dynamics(k, nullptr, nullptr, impl_->gravity());
  return {-tau[0], -tau[1], -tau[2]};
}

}  // namespace fdtune::models
