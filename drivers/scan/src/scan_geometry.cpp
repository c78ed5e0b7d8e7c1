#include "r2d/scan/scan_geometry.hpp"

#include <charconv>
#include <string>
#include <cmath>
#include <numbers>

namespace r2d::scan {

ScanGeometry::ScanGeometry(const PpValues& pp) : pp_(pp), scan_period_s_(60.0 / pp.scan_rpm) {}

Result<ScanGeometry> ScanGeometry::from_pp(const PpValues& pp) {
    if (pp.ares <= 0) return fail("ARES must be positive");
    if (pp.amin < 0) return fail("AMIN must not be negative");
    if (pp.amax < pp.amin) return fail("AMAX must not be below AMIN");
    if (pp.amax - pp.amin >= pp.ares) return fail("AMAX-AMIN must be below ARES");
    if (pp.afrt < pp.amin || pp.afrt > pp.amax) return fail("AFRT must lie in AMIN..AMAX");
    if (pp.scan_rpm <= 0) return fail("SCAN must be positive");
    if (pp.dmin_mm <= 0) return fail("DMIN must be positive");
    if (pp.dmax_mm <= pp.dmin_mm) return fail("DMAX must be above DMIN");
    return ScanGeometry(pp);
}

Result<ScanGeometry> ScanGeometry::from_pp(
    const std::function<std::string_view(std::string_view)>& lookup) {
    PpValues pp;
    struct Field {
        std::string_view key;
        std::int32_t* target;
    };
    const Field fields[] = {{"DMIN", &pp.dmin_mm}, {"DMAX", &pp.dmax_mm}, {"ARES", &pp.ares},
                            {"AMIN", &pp.amin},    {"AMAX", &pp.amax},    {"AFRT", &pp.afrt},
                            {"SCAN", &pp.scan_rpm}};
    for (const Field& f : fields) {
        const std::string_view text = lookup(f.key);
        if (text.empty()) return fail("PP has no " + std::string(f.key));
        const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), *f.target);
        if (ec != std::errc{} || end != text.data() + text.size())
            return fail("PP " + std::string(f.key) + " is not an integer: '" + std::string(text) + "'");
    }
    return from_pp(pp);
}

ScanGeometry ScanGeometry::utm30lx() { return ScanGeometry(PpValues{}); }

double ScanGeometry::angle_rad(double step) const noexcept {
    return (step - pp_.afrt) * 2.0 * std::numbers::pi / pp_.ares;
}

std::int64_t ScanGeometry::step_time_offset_ns(double step) const noexcept {
    return std::llround(step_time_offset_s(step) * 1e9);
}

ScanGeometry ScanGeometry::with_scan_period_s(double period_s) const {
    ScanGeometry g = *this;
    if (period_s > 0) g.scan_period_s_ = period_s;
    return g;
}

}  // namespace r2d::scan
