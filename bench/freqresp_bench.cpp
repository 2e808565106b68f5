// Frequency response of 15 state-space models (3x3, order 18, discrete, Ts = 1 ms) on 500
// log-spaced frequencies: fdtune's evaluator (modal form, Hessenberg fallback) against a dense LU
// solve per frequency (the baseline), in the same run. Prints a Markdown table for BENCHMARKS.md.
#include "malloc_setup.h"
#include "fdtune/engine/lti.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>
#include <thread>
#include <vector>

using namespace fdtune;

namespace {

StateSpace random_discrete(std::mt19937& rng, int n, int ny, int nu, double ts) {
  std::normal_distribution<double> g;
  MatrixXd a(n, n), b(n, nu), c(ny, n), d(ny, nu);
  for (auto* m : {&a, &b, &c, &d})
    for (Eigen::Index i = 0; i < m->rows(); ++i)
      for (Eigen::Index j = 0; j < m->cols(); ++j) (*m)(i, j) = g(rng);
  a *= 0.98 / a.eigenvalues().cwiseAbs().maxCoeff();
  return StateSpace(a, b, c, d, ts);
}

struct Timing {
  double min_ms, median_ms;
};

// Wall time over repeats: the minimum is the figure least disturbed by other processes on a
// shared machine; the median is printed beside it.
template <typename F>
Timing time_ms(F&& f, int repeats) {
  std::vector<double> t;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(t.begin(), t.end());
  return {t.front(), t[t.size() / 2]};
}

double load_average() {
  std::FILE* f = std::fopen("/proc/loadavg", "r");
  double l = -1.0;
  if (f != nullptr) {
    if (std::fscanf(f, "%lf", &l) != 1) l = -1.0;
    std::fclose(f);
  }
  return l;
}

}  // namespace

int main(int, char** argv) {
  fdtune::configure_malloc(argv);
  const int models = 15, order = 18, nf = 500, repeats = 21;
  const double ts = 1e-3;
  std::mt19937 rng(2024);
  std::vector<StateSpace> sys;
  for (int i = 0; i < models; ++i) sys.push_back(random_discrete(rng, order, 3, 3, ts));
  VectorXd w(nf);
  for (int k = 0; k < nf; ++k) w[k] = 1.0 * std::pow(std::numbers::pi / ts / 1.0, double(k) / (nf - 1));

  double checksum = 0.0, worst = 0.0;
  const Timing t_fdtune = time_ms(
      [&] {
        for (const auto& s : sys) {
          const FrequencyResponse r = frequency_response(s, w);
          checksum += std::abs(r.data.back()(0, 0));
        }
      },
      repeats);
  // The same calls with the models split over 2 threads (one evaluator per model).
  const Timing t_fdtune2 = time_ms(
      [&] {
        double part[2] = {0.0, 0.0};
        auto work = [&](int t) {
          for (int i = t; i < models; i += 2)
            part[t] += std::abs(frequency_response(sys[static_cast<std::size_t>(i)], w).data.back()(0, 0));
        };
        std::thread other(work, 1);
        work(0);
        other.join();
        checksum += part[0] + part[1];
      },
      repeats);
  const Timing t_dense = time_ms(
      [&] {
        for (const auto& s : sys) {
          const MatrixXcd a = s.A.cast<cd>(), b = s.B.cast<cd>(), c = s.C.cast<cd>(), d = s.D.cast<cd>();
          for (int k = 0; k < nf; ++k) {
            const cd z = frequency_point(w[k], ts);
            const MatrixXcd m = z * MatrixXcd::Identity(order, order) - a;
            const MatrixXcd g = c * m.partialPivLu().solve(b) + d;
            checksum += std::abs(g(0, 0));
          }
        }
      },
      repeats);
  // Agreement between the two methods (so the speed comparison is between equal answers).
  for (const auto& s : sys) {
    const FrequencyResponse r = frequency_response(s, w);
    for (int k = 0; k < nf; k += 7) {
      const cd z = frequency_point(w[k], ts);
      const MatrixXcd m = z * MatrixXcd::Identity(order, order) - s.A.cast<cd>();
      const MatrixXcd g = s.C.cast<cd>() * m.partialPivLu().solve(s.B.cast<cd>()) + s.D.cast<cd>();
      worst = std::max(worst, (r.data[k] - g).norm() / g.norm());
    }
  }
  long long fallbacks = 0, modal_models = 0;
  for (const auto& s : sys) {
    FrequencyEvaluator eval(s);
    MatrixXcd out;
    for (int k = 0; k < nf; ++k) eval.evaluate(frequency_point(w[k], ts), out);
    fallbacks += eval.fallbacks();
    modal_models += eval.modal() ? 1 : 0;
  }
  const double per = 1e3 / (models * nf);
  std::printf("| method | 15 models x 500 frequencies (3x3, order 18), min | median | per model-frequency (min) |\n");
  std::printf("|---|---|---|---|\n");
  std::printf("| fdtune `frequency_response`, 1 thread | %.3f ms | %.3f ms | %.3f us |\n", t_fdtune.min_ms,
              t_fdtune.median_ms, per * t_fdtune.min_ms);
  std::printf("| fdtune `frequency_response`, models over 2 threads | %.3f ms | %.3f ms | %.3f us |\n", t_fdtune2.min_ms,
              t_fdtune2.median_ms, per * t_fdtune2.min_ms);
  std::printf("| baseline: dense LU per frequency, 1 thread | %.3f ms | %.3f ms | %.3f us |\n", t_dense.min_ms,
              t_dense.median_ms, per * t_dense.min_ms);
  std::printf("\n%d repeats, load average %.2f; speed-up (1 thread, min) %.1fx; goal <= 5 ms (1 thread): %s; "
              "max relative difference between methods %.2e (checksum %.6g)\n",
              repeats, load_average(), t_dense.min_ms / t_fdtune.min_ms, t_fdtune.min_ms <= 5.0 ? "met" : "NOT met",
              worst, checksum);
  std::printf("modal form used for %lld of %d models; Hessenberg fallback at %lld of %d points\n", modal_models,
              models, fallbacks, models * nf);
  return 0;
}
