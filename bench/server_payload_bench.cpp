// The Bode plot payload of a measured grid's size (15 operating points × 500 frequencies × 3×3
// channels, with variances): time to build it and its size, as JSON text (rounded to 0.01 dB /
// 0.01 deg) and as the float32 binary frame, side by side. Build in Release; run bench_server_payload.
#include "fdtune/engine/codecs.h"
#include "fdtune/engine/synthesis/plant_family.h"
#include "fdtune/server/workflows.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

/// The seeded synthetic set: the parametric 3×3 plant family at 15 scheduling values, with a
/// seeded relative sample variance of about 1e-4 per entry.
fdtune::FrequencyResponseSet synthetic_grid() {
  std::vector<double> sigmas;
  for (int p = 0; p < 15; ++p) sigmas.push_back(-1.0 + 2.0 * p / 14.0);
  fdtune::FrequencyResponseSet set = fdtune::synthesis::plant_family_frf({}, sigmas, 500);
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  for (auto& op : set.operating_points) {
    op.variance.clear();
    for (const auto& g : op.response) {
      fdtune::MatrixXd v(g.rows(), g.cols());
      for (Eigen::Index i = 0; i < g.rows(); ++i)
        for (Eigen::Index j = 0; j < g.cols(); ++j) v(i, j) = 1e-4 * u(rng) * std::norm(g(i, j));
      op.variance.push_back(v);
    }
  }
  return set;
}

}  // namespace

int main() {
  const fdtune::FrequencyResponseSet set = synthetic_grid();
  std::printf("Bode payload of %zu points x %lld frequencies x %lldx%lld channels (variance: yes), best of 5\n\n",
              set.operating_points.size(), static_cast<long long>(set.nf()), static_cast<long long>(set.ny()),
              static_cast<long long>(set.nu()));
  double build = 1e30, dump = 1e30, binary = 1e30;
  std::size_t json_bytes = 0, binary_bytes = 0, header_bytes = 0;
  for (int run = 0; run < 5; ++run) {
    auto t0 = Clock::now();
    const nlohmann::json payload = fdtune::server::bode_payload(set);
    build = std::min(build, ms_since(t0));
    t0 = Clock::now();
    const std::string text = fdtune::dump_json_checked(payload);
    dump = std::min(dump, ms_since(t0));
    json_bytes = text.size();
    t0 = Clock::now();
    const fdtune::server::BinaryPayload frame = fdtune::server::bode_payload_binary(set);
    const std::string header = frame.header.dump();
    binary = std::min(binary, ms_since(t0));
    binary_bytes = frame.data.size();
    header_bytes = header.size();
  }
  std::printf("| form | build (ms) | serialise (ms) | total (ms) | size (bytes) |\n|---|---|---|---|---|\n");
  std::printf("| JSON text | %.1f | %.1f | %.1f | %zu |\n", build, dump, build + dump, json_bytes);
  std::printf("| float32 frame + JSON header | %.1f (both) | - | %.1f | %zu + %zu |\n", binary, binary, binary_bytes, header_bytes);
  return 0;
}
