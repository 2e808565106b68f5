#include "parallel.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

namespace fdtune::detail {

namespace {

/// Helper threads kept between calls: a solver iteration makes ~15 fork-join passes, and a
/// fresh thread per pass costs its start-up (and its thread_local scratch is allocated anew). One job at a
/// time; a call that finds the pool busy (another caller's job, or a nested call from a job)
/// gets fresh threads instead.
class Pool {
 public:
  static Pool& get() {
    static Pool pool;
    return pool;
  }
  /// fn over [0, units) on the caller (worker 0) and `helpers` pool threads (workers 1..);
  /// false if the pool is busy.
  bool run(int units, int helpers, const std::function<void(int, int)>& fn) {
    bool idle = false;
    if (!busy_.compare_exchange_strong(idle, true)) return false;
    {
      std::lock_guard<std::mutex> lk(m_);
      while (static_cast<int>(threads_.size()) < helpers) {
        const int id = static_cast<int>(threads_.size());
        threads_.emplace_back([this, id] { loop(id); });
      }
      fn_ = &fn;
      units_ = units;
      next_.store(0);
      helpers_ = helpers;
      pending_.store(helpers);
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    work(0);
    for (int spin = 0; spin < kSpin && pending_.load(std::memory_order_acquire) > 0; ++spin) pause();
    {
      std::unique_lock<std::mutex> lk(m_);
      done_.wait(lk, [&] { return pending_.load(std::memory_order_acquire) == 0; });
      fn_ = nullptr;
    }
    busy_.store(false);
    return true;
  }
  ~Pool() {
    {
      std::lock_guard<std::mutex> lk(m_);
      stop_ = true;
      generation_.fetch_add(1, std::memory_order_release);
    }
    wake_.notify_all();
    for (std::thread& t : threads_) t.join();
  }

 private:
  /// Pause iterations (tens of microseconds in all) before a wait blocks: the passes of an
  /// iteration often follow each other closely, and a futex wake-up costs more than that spin.
  static constexpr int kSpin = 4000;
  static void pause() {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
  }
  void work(int worker) {
    for (int i = next_.fetch_add(1); i < units_; i = next_.fetch_add(1)) (*fn_)(i, worker);
  }
  void loop(int id) {
    long seen = 0;
    bool worked = false;  // only a helper of the last job spins (a pool grown by one wide call
                          // keeps threads that narrower jobs do not use: they sleep)
    for (;;) {
      if (worked)
        for (int spin = 0; spin < kSpin && generation_.load(std::memory_order_acquire) == seen; ++spin) pause();
      worked = false;
      {
        std::unique_lock<std::mutex> lk(m_);
        wake_.wait(lk, [&] { return generation_.load(std::memory_order_acquire) != seen; });
        seen = generation_.load(std::memory_order_acquire);
        if (stop_) return;
        if (id >= helpers_) continue;  // (not one of this job's helpers)
      }
      work(id + 1);
      worked = true;
      if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) {
        std::lock_guard<std::mutex> lk(m_);  // (the caller tests pending_ under it: no lost wake-up)
        done_.notify_one();
      }
    }
  }
  std::atomic<bool> busy_{false};  ///< a job runs (a flag, not a mutex: a nested call may come from its caller)
  std::mutex m_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> threads_;
  const std::function<void(int, int)>* fn_ = nullptr;
  int units_ = 0, helpers_ = 0;
  std::atomic<int> next_{0}, pending_{0};
  std::atomic<long> generation_{0};
  bool stop_ = false;
};

}  // namespace

void parallel_for(int units, int threads, const std::function<void(int, int)>& fn) {
  if (units <= 0) return;
  const int workers = std::max(1, std::min(threads, units));
  if (workers == 1) {
    for (int i = 0; i < units; ++i) fn(i, 0);
    return;
  }
  if (Pool::get().run(units, workers - 1, fn)) return;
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
