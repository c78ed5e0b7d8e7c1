// Replaces the global allocation functions of the test binary to track live heap bytes, so a
// test can see whether a decoder grows while it eats garbage or a declared size. Kept in its own translation
// unit so the replacements are never inlined into a new/delete pair.
#include "live_heap.hpp"

#if defined(__SANITIZE_ADDRESS__)
// AddressSanitizer owns the allocation functions and counts live bytes itself.
// (sanitizer/allocator_interface.h is not always installed; this is its declaration.)
extern "C" std::size_t __sanitizer_get_current_allocated_bytes();

std::size_t r2d::test::live_heap_bytes() noexcept { return __sanitizer_get_current_allocated_bytes(); }
std::size_t r2d::test::allocation_count() noexcept { return 0; }
bool r2d::test::counts_allocations() noexcept { return false; }

#else
#include <malloc.h>

#include <atomic>
#include <cstdlib>
#include <new>

namespace {
std::atomic<std::size_t> g_live_bytes{0};
std::atomic<std::size_t> g_allocations{0};
}  // namespace

std::size_t r2d::test::live_heap_bytes() noexcept { return g_live_bytes.load(); }
std::size_t r2d::test::allocation_count() noexcept { return g_allocations.load(); }
bool r2d::test::counts_allocations() noexcept { return true; }

void* operator new(std::size_t n) {
    void* p = std::malloc(n == 0 ? 1 : n);
    if (p == nullptr) throw std::bad_alloc();
    g_live_bytes += malloc_usable_size(p);
    ++g_allocations;
    return p;
}
void operator delete(void* p) noexcept {
    if (p == nullptr) return;
    g_live_bytes -= malloc_usable_size(p);
    std::free(p);
}
void operator delete(void* p, std::size_t) noexcept { operator delete(p); }
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete[](void* p) noexcept { operator delete(p); }
void operator delete[](void* p, std::size_t) noexcept { operator delete(p); }

#endif
