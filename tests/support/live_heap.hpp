// Live heap bytes of the test binary (see live_heap.cpp).
#pragma once

#include <cstddef>

namespace r2d::test {
/// Bytes currently allocated through the global operator new.
std::size_t live_heap_bytes() noexcept;
/// Calls of the global operator new so far (0 when a sanitizer owns the allocator).
std::size_t allocation_count() noexcept;
/// False when a sanitizer owns the allocator and allocation_count() is not available.
bool counts_allocations() noexcept;
}  // namespace r2d::test
