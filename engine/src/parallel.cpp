#include "parallel.h"

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace fdtune::detail {

void parallel_for(int units, int threads, const std::function<void(int, int)>& fn) {
  if (units <= 0) return;
  const int workers = std::max(1, std::min(threads, units));
  if (workers == 1) {
    for (int i = 0; i < units; ++i) fn(i, 0);
    return;
  }
  std::atomic<int> next{0};
  auto worker = [&](int w) {
    for (int i = next.fetch_add(1); i < units; i = next.fetch_add(1)) fn(i, w);
  };
  std::vector<std::thread> pool;
  pool.reserve(workers - 1);
  for (int t = 1; t < workers; ++t) pool.emplace_back(worker, t);
  worker(0);
  for (std::thread& t : pool) t.join();
}

}  // namespace fdtune::detail
