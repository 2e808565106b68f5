// Simbody translation unit: compiled as C++17 (see models/CMakeLists.txt). No Eigen here.
#include "fdtune/models/simbody_check.h"

#include <Simbody.h>

#include <algorithm>
#include <cmath>

namespace fdtune::models {

EnergyDrift double_pendulum_energy_drift(double seconds, double accuracy) {
  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter(system);
  SimTK::GeneralForceSubsystem forces(system);
  SimTK::Force::UniformGravity gravity(forces, matter, SimTK::Vec3(0, -9.81, 0));
  const SimTK::Body::Rigid link(SimTK::MassProperties(1.0, SimTK::Vec3(0), SimTK::Inertia(0.01)));
  SimTK::MobilizedBody::Pin upper(matter.Ground(), SimTK::Transform(SimTK::Vec3(0)), link,
                                  SimTK::Transform(SimTK::Vec3(0, 0.5, 0)));
  SimTK::MobilizedBody::Pin lower(upper, SimTK::Transform(SimTK::Vec3(0)), link,
                                  SimTK::Transform(SimTK::Vec3(0, 0.5, 0)));
  SimTK::State state = system.realizeTopology();
  upper.setOneQ(state, 0, 1.0);
  lower.setOneQ(state, 0, -0.5);
  system.realize(state, SimTK::Stage::Dynamics);

  EnergyDrift out;
  out.initial_energy = system.calcEnergy(state);
  SimTK::RungeKuttaMersonIntegrator integrator(system);
  integrator.setAccuracy(accuracy);
  SimTK::TimeStepper stepper(system, integrator);
  stepper.initialize(state);
  const double dt = 0.01;
  for (double t = dt; t <= seconds + 1e-12; t += dt) {
    stepper.stepTo(t);
    const SimTK::State& s = integrator.getState();
    system.realize(s, SimTK::Stage::Dynamics);
    const double drift = std::abs(system.calcEnergy(s) - out.initial_energy) / std::abs(out.initial_energy);
    out.max_relative_drift = std::max(out.max_relative_drift, drift);
    ++out.steps;
  }
  return out;
}

}  // namespace fdtune::models
