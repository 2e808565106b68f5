#pragma once
// Analysis of the negative-feedback loop L = P K of a measured plant and a controller.

namespace fdtune {

/// Open-loop poles of the plant that its FRF cannot show; the Nyquist count needs them.
struct PlantPoles {
  int unstable = 0;     ///< poles with Re s > 0 (|z| > 1)
  int integrators = 0;  ///< poles at s = 0 (z = 1), around which the Nyquist contour is indented
};

}  // namespace fdtune
