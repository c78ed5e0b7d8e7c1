// The sweep file (calib::read_sweep: what r2dcalib reads), in memory. Properties: never an
// exception or a sanitizer report; a refusal says what and where; the heap follows the bytes
// read, not the sizes the header declares; an accepted file, written back with write_sweep, reads
// back to a sweep that writes the very same bytes. Flag 7: the checksum line is recomputed first,
// so that mutations get past it to the payload and the sweep's checks.
#include "fuzz_util.hpp"

#include "r2d/calib/sweep_file.hpp"

#include <cstdio>
#include <sstream>
#include <string>

namespace {

using r2d::calib::SweepReadResult;

/// Replaces the hex of the last "crc32 " line by the CRC of every byte before it.
void fix_crc(std::string& file) {
    const std::size_t at = file.rfind("\ncrc32 ");
    if (at == std::string::npos || file.size() < at + 7 + 8) return;
    const std::uint32_t crc = r2d::calib::sweep_file_crc32(std::as_bytes(std::span<const char>(file.data(), at + 1)));
    char hex[9];
    std::snprintf(hex, sizeof hex, "%08x", static_cast<unsigned>(crc));
    file.replace(at + 7, 8, hex);
}

SweepReadResult read(const std::string& bytes, std::size_t& heap_peak) {
    const std::size_t base = r2d::fuzz::heap_bytes();
    std::istringstream in(bytes);
    SweepReadResult r = r2d::calib::read_sweep(in);
    heap_peak = r2d::fuzz::heap_bytes() - std::min(base, r2d::fuzz::heap_bytes());
    return r;
}

std::string write(const SweepReadResult& r) {
    std::ostringstream out;
    try {
        r2d::calib::write_sweep(out, *r.sweep, r.meta);
    } catch (const std::exception& e) {
        r2d::fuzz::fail("write_sweep accepts what read_sweep accepted", e.what());
    }
    return out.str();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const auto in = r2d::fuzz::ChunkedInput::parse(data, size);
    std::string file(in.stream);
    if (in.flag7) fix_crc(file);
    std::size_t heap = 0;
    const SweepReadResult r = read(file, heap);
    // What stays allocated after the read is the sweep itself: 42 bytes of arrays per ray of
    // 42 bytes read, plus the header's texts.
    R2D_FUZZ_CHECK(heap <= 4 * file.size() + (64u << 10), "reading " + std::to_string(file.size()) + " bytes keeps " + std::to_string(heap));
    if (!r.sweep) {
        R2D_FUZZ_CHECK(!r.error.empty(), "a refusal without an error");
        return 0;
    }
    R2D_FUZZ_CHECK(r.error.empty(), "an accepted file with an error: " + r.error);
    const std::string first = write(r);
    std::size_t ignored = 0;
    const SweepReadResult again = read(first, ignored);
    R2D_FUZZ_CHECK(again.sweep.has_value(), "the rewritten file is refused: " + again.error);
    R2D_FUZZ_CHECK(write(again) == first, "the rewritten file does not read back the same");
    return 0;
}
