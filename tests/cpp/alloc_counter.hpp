// Counts operator new calls while counting is on: include in exactly one source file of a test
// executable (it replaces the global operator new / delete of that executable).
#pragma once

#include <sys/prctl.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <new>

namespace dse::test {
inline std::atomic<bool> g_count_allocations{false};
inline std::atomic<long> g_allocations{0};

/// False on the planner's map prefetch thread ("dse-prefetch"): it builds the next window with
/// OpenCV, which allocates, while the cycle's own threads (the caller and the pool) must not.
inline bool counted_thread() {
  char name[16] = {};
  prctl(PR_GET_NAME, name);  // the calling thread's name: a syscall, no allocation
  return std::strcmp(name, "dse-prefetch") != 0;
}

/// Allocations (operator new) made by f() on any thread but the map prefetch thread.
template <class F>
long allocations_of(F&& f) {
  g_allocations = 0;
  g_count_allocations = true;
  f();
  g_count_allocations = false;
  return g_allocations.load();
}
}  // namespace dse::test

void* operator new(std::size_t size) {
  if (dse::test::g_count_allocations.load(std::memory_order_relaxed) &&
      dse::test::counted_thread()) {
    ++dse::test::g_allocations;
  }
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
