// Counts operator new calls while counting is on: include in exactly one source file of a test
// executable (it replaces the global operator new / delete of that executable).
#pragma once

#include <atomic>
#include <cstdlib>
#include <new>

namespace dse::test {
inline std::atomic<bool> g_count_allocations{false};
inline std::atomic<long> g_allocations{0};

/// Allocations (operator new) made by f().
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
  if (dse::test::g_count_allocations.load(std::memory_order_relaxed)) ++dse::test::g_allocations;
  if (void* p = std::malloc(size ? size : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return operator new(size); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
