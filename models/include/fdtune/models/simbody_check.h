#pragma once
// A conservative Simbody double pendulum, integrated to check that the Simbody build (C++17
// translation units behind this C++20 interface) and its integrator work in this build.

namespace fdtune::models {

struct EnergyDrift {
  double initial_energy = 0.0;   ///< J
  double max_relative_drift = 0.0;  ///< max_t |E(t) - E(0)| / |E(0)|
  int steps = 0;                 ///< reports taken
};

/// Integrates a frictionless double pendulum (1 kg, 0.5 m links) for `seconds` with the given
/// integrator accuracy and reports the total-energy drift.
EnergyDrift double_pendulum_energy_drift(double seconds, double accuracy);

}  // namespace fdtune::models
