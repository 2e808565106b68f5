// The engine's fork-join loop (engine/src/parallel.h): every unit runs once, on a worker index
// below the thread count, also when calls nest or come from several threads at once (the pool
// is busy then and the call gets its own threads).
#include "parallel.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

namespace {

using fdtune::detail::parallel_for;

/// Runs `units` units on `threads` threads; true if each ran once on a valid worker.
bool each_once(int units, int threads) {
  std::vector<std::atomic<int>> runs(static_cast<size_t>(units));
  std::atomic<bool> workers_ok{true};
  parallel_for(units, threads, [&](int u, int w) {
    runs[static_cast<size_t>(u)].fetch_add(1);
    if (w < 0 || w >= std::max(1, threads)) workers_ok.store(false);
  });
  for (const auto& r : runs)
    if (r.load() != 1) return false;
  return workers_ok.load();
}

TEST(ParallelFor, EveryUnitOnceOnAValidWorker) {
  for (int threads : {1, 2, 3, 8})
    for (int units : {0, 1, 2, 7, 1000}) EXPECT_TRUE(each_once(units, threads)) << units << " units, " << threads << " threads";
}

TEST(ParallelFor, ManyCallsInARow) {
  // The pool's helpers are reused from call to call (and spin, then sleep, in between).
  std::atomic<long> sum{0};
  for (int call = 0; call < 3000; ++call) parallel_for(16, 2, [&](int u, int) { sum.fetch_add(u); });
  EXPECT_EQ(sum.load(), 3000L * (15 * 16 / 2));
}

TEST(ParallelFor, NestedCallsComplete) {
  std::atomic<int> inner{0};
  parallel_for(6, 2, [&](int, int) { parallel_for(5, 2, [&](int, int) { inner.fetch_add(1); }); });
  EXPECT_EQ(inner.load(), 30);
}

TEST(ParallelFor, ConcurrentCallersEachGetAllTheirUnits) {
  std::vector<std::thread> callers;
  std::atomic<int> bad{0};
  for (int c = 0; c < 4; ++c)
    callers.emplace_back([&] {
      for (int call = 0; call < 200; ++call)
        if (!each_once(37, 2)) bad.fetch_add(1);
    });
  for (std::thread& t : callers) t.join();
  EXPECT_EQ(bad.load(), 0);
}

}  // namespace
