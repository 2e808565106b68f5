#pragma once
// The 3-DOF cylindrical arm of the robotic-arm paper (Section 2-3) as a multibody simulation.
//
// Chain: ground → turret (q1 = θ about the vertical axis) → upper arm (q2, shoulder at height l1)
// → forearm (q3, elbow) → tool point. Each joint i has a motor rotor (angle v_i relative to the
// body carrying its stator) driving the link through a strain-wave gear of ratio R_i with
// torsional stiffness K_i and damping D_i (link side) and a pure kinematic error ε_i(v_i)
// (eq. 5: ε = R·q − v in the rigid case). The gear deflection and its torque on the link are
//   δ_i = (v_i + ε_i(v_i))/R_i − q_i,   τ_i = K_i δ_i + D_i δ̇_i,
// and the torque on the rotor is −τ_i (1 + ε_i'(v_i))/R_i, derived from the potential ½K_iδ_i²
// and the dissipation ½D_iδ̇_i², so the transmission conserves energy when D_i = 0.
//
// This header exposes no Simbody type; the Simbody model lives in a C++17 translation unit, the
// compiled (Eigen) evaluation of the same equations in models/src/compiled_arm.cpp.

#include <array>
#include <memory>
#include <string>
#include <vector>

namespace fdtune::models {

/// One term amplitude·sin(order·v + phase) of the kinematic error ε(v), v the motor angle (rad).
struct KinematicErrorHarmonic {
  double order = 2.0;      ///< cycles per motor revolution (2 = twice the wave-generator rate;
                           ///< 1/R = once per output revolution, the low-frequency trend)
  double amplitude = 0.0;  ///< rad, motor side (the link sees amplitude/R)
  double phase = 0.0;      ///< rad
};

/// Motor, strain-wave gear and encoders of one joint.
struct ArmJointParameters {
  std::string name;
  double gear_ratio = 100.0;               ///< R (motor rad per link rad), > 0
  double rotor_inertia = 0.0;              ///< kg·m², motor side, about the rotor axis, > 0
  double rotor_mass = 0.0;                 ///< kg, > 0 (coaxial, on the stator's body)
  double stiffness = 0.0;                  ///< K, N·m/rad, link side, > 0
  double damping = 0.0;                    ///< D, N·m·s/rad, link side, ≥ 0
  double motor_friction = 0.0;             ///< viscous, N·m·s/rad, motor side, ≥ 0
  double torque_limit = 0.0;               ///< N·m, motor side, > 0
  double joint_encoder_counts = 0.0;       ///< counts per link revolution, > 0
  double motor_encoder_counts = 0.0;       ///< counts per motor revolution, > 0
  std::vector<KinematicErrorHarmonic> kinematic_error;
};

/// Rigid body of one link. The frame of the upper arm and forearm has its origin at the joint,
/// z along the joint axis, y along the link (see cylindrical_arm.json).
struct ArmLinkParameters {
  double mass = 0.0;             ///< kg, > 0
  double com_distance = 0.0;     ///< m, from the joint along the link (0 for the turret)
  double inertia_axis = 0.0;     ///< kg·m², about the COM, parallel to the joint axis, > 0
  double inertia_along = 0.0;    ///< kg·m², about the COM, along the link (turret: transverse), > 0
  double inertia_across = 0.0;   ///< kg·m², about the COM, the third principal axis, > 0
};

/// Everything in models/cylindrical_arm.json (schema "fdtune.cylindrical_arm/1").
struct CylindricalArmParameters {
  double l1 = 0.30;   ///< m, shoulder height above the base
  double l2 = 0.35;   ///< m, upper arm (shoulder to elbow)
  double l3 = 0.35;   ///< m, forearm (elbow to tool point)
  double gravity = 9.81;  ///< m/s², ≥ 0
  double tool_mass = 0.0; ///< kg, point mass at the tool, ≥ 0
  std::array<ArmLinkParameters, 3> links;    ///< turret, upper arm, forearm
  std::array<ArmJointParameters, 3> joints;  ///< base (q1), shoulder (q2), elbow (q3)

  /// Throws std::invalid_argument naming the field (e.g. "joints[1].stiffness") and the value.
  void validate() const;
};

/// Parses and validates a parameter document (JSON text). Unknown keys are rejected, keys
/// starting with "_" are comments. Errors name the JSON path.
CylindricalArmParameters parse_cylindrical_arm(const std::string& json_text);
/// Reads and parses a parameter file; errors are prefixed with the path.
CylindricalArmParameters load_cylindrical_arm(const std::string& path);

/// ε(v) and dε/dv of one joint (motor rad).
double kinematic_error(const ArmJointParameters& joint, double motor_angle);
double kinematic_error_slope(const ArmJointParameters& joint, double motor_angle);

/// Generalised state: link angles q, motor angles v and their rates (rad, rad/s).
struct ArmState {
  std::array<double, 3> q{};
  std::array<double, 3> v{};
  std::array<double, 3> q_dot{};
  std::array<double, 3> v_dot{};
};

/// Time integration of the arm with motor torques held constant between calls (zero-order hold).
class CylindricalArmSimulation {
 public:
  /// Which implementation evaluates the equations of motion.
  enum class Dynamics {
    Simbody,   ///< the Simbody multibody model (the reference)
    Compiled,  ///< the same tree, mass properties and forces evaluated directly in Eigen (composite-
               ///< rigid-body mass matrix + Newton-Euler bias, 6×6 Cholesky); needs fixed_step > 0;
               ///< validated against Simbody in tests/models/cylindrical_arm_compiled_test.cpp
  };

  struct Options {
    bool gravity = true;        ///< false: no gravity
    bool damping = true;        ///< false: gear damping and motor friction are zero
    double accuracy = 1e-8;     ///< relative accuracy of the error-controlled integrator
    /// > 0: classical fixed-step RK4 with at most this step (s), no restart when the torques
    /// change (fast; accuracy set by the step); 0: Simbody's error-controlled Runge-Kutta-Merson
    /// at `accuracy`, reinitialised at every torque change (Dynamics::Simbody only).
    double fixed_step = 0.0;
    Dynamics dynamics = Dynamics::Simbody;
  };

  CylindricalArmSimulation(const CylindricalArmParameters& parameters, const Options& options);
  ~CylindricalArmSimulation();
  CylindricalArmSimulation(const CylindricalArmSimulation&) = delete;
  CylindricalArmSimulation& operator=(const CylindricalArmSimulation&) = delete;

  /// Restarts at `state` and `time` (s); motor torques are reset to zero.
  void reset(const ArmState& state, double time = 0.0);
  /// Motor torques (N·m, motor side) applied from now on; not clipped here (the driver limits).
  void set_motor_torques(const std::array<double, 3>& torques);
  /// Integrates to time() + dt (dt > 0, s).
  void advance(double dt);

  double time() const;
  ArmState state() const;
  /// Kinetic + gravitational + gear elastic energy (J).
  double energy() const;
  /// Tool point [r; θ; h] (m, rad, m) from the multibody geometry (independent of the FK code).
  std::array<double, 3> tool_position() const;
  /// Generalised accelerations [q̈ (3); v̈ (3)] (rad/s²) at the current state and motor torques.
  std::array<double, 6> accelerations() const;
  /// Gear deflections δ_i (rad, link side).
  std::array<double, 3> gear_deflection() const;

  /// Rest state at link angles q: gear deflections balance gravity; `holding_torques` receives the
  /// motor torques (N·m) that keep it at rest.
  ArmState equilibrium(const std::array<double, 3>& q, std::array<double, 3>* holding_torques = nullptr) const;

  const CylindricalArmParameters& parameters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdtune::models
