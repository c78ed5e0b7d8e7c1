// The sweep file codec: bit-exact round trips (arrays, geometry, epoch, meta, truth), and a
// reader that turns every kind of damage into an error naming it — truncation at every byte,
// every single-bit flip, wrong magic and version, missing, duplicate and unknown keys, malformed
// and absurd values, payloads that fail Sweep::check — whatever chunks the stream delivers.
#include "calib_scenes.hpp"

#include "r2d/calib/sweep_file.hpp"

#include <catch2/catch.hpp>

#include <bit>
#include <cstring>
#include <limits>
#include <sstream>

using namespace r2d::calib;
using r2d::calib::test::deg;

using r2d::calib::test::kNaN;

namespace {


// An 11-step geometry (steps 535..545) so a whole file is ~1 kB and every byte can be attacked.
ScanGeometry tiny_geometry() {
    PpValues pp;
    pp.amin = 535;
    pp.amax = 545;
    auto g = ScanGeometry::from_pp(pp);
    return g.value().with_scan_period_s(0.02505);  // a motor a little slow
}

Sweep tiny_sweep() {
    Sweep s;
    s.geometry = tiny_geometry();
    s.epoch_ns = 1'234'567'890'123LL;
    s.resize(3);
    for (Eigen::Index scan = 0; scan < 3; ++scan) {
        s.scans[static_cast<std::size_t>(scan)] = {100 + static_cast<std::uint64_t>(scan) * 2, 0.1 + 0.025 * scan};
        for (std::int32_t step = 535; step <= 545; ++step) {
            const Eigen::Index k = s.index(scan, step);
            s.range_m[k] = 1.0 + 0.1 * static_cast<double>(k) + 1e-13;  // digits a text format would lose
            s.intensity[k] = static_cast<std::uint16_t>(1000 + 37 * k);
            s.time_s[k] = s.scans[static_cast<std::size_t>(scan)].stamp_s + step * 1.7361e-5;
            s.pan_rad[k] = 0.00873 * static_cast<double>(k) / 11.0 + 1.0 / 3.0;
            s.pan_sigma_rad[k] = 1e-5;
            s.tilt_rad[k] = -0.01;
        }
    }
    s.range_m[4] = kNaN;  // an error code
    return s;
}

SweepFileMeta busy_meta() {
    SweepFileMeta meta;
    meta.source = "r2dsim 0.1.0";
    meta.created_utc = "2026-12-16T11:00:00Z";
    meta.device = "H1234567";
    RigInstallation truth;
    truth.alpha_rad = deg(3.75) + 1e-17;
    truth.gamma_rad = -0.1 / 3.0;
    truth.psi_rad = 1e-300;
    truth.t_m = {0.021, -0.013, 1.0 / 7.0};
    truth.range_offset_m = 0.012;
    truth.latency_s = 0.004;
    truth.tilt_lever_arm_m = {0.0, -0.0, 0.05};
    truth.tilt_zero_error_rad = deg(0.2);
    truth.tilt_axis = {0.1, 0.99, -0.05};
    meta.truth = truth;
    meta.notes = {{"room", "analysis room 6 x 5 m"}, {"sigma_mm", "10"}, {"empty", ""}};
    return meta;
}

std::string encode(const Sweep& s, const SweepFileMeta& meta = {}) {
    std::ostringstream out;
    write_sweep(out, s, meta);
    return out.str();
}

SweepReadResult decode(const std::string& bytes) {
    std::istringstream in(bytes);
    return read_sweep(in);
}

template <typename T>
bool same_bits(const T& a, const T& b) {
    return a.size() == b.size() &&
           std::memcmp(a.data(), b.data(), static_cast<std::size_t>(a.size()) * sizeof(*a.data())) == 0;
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

void require_same(const Sweep& a, const Sweep& b) {
    CHECK(a.geometry.pp().dmin_mm == b.geometry.pp().dmin_mm);
    CHECK(a.geometry.pp().dmax_mm == b.geometry.pp().dmax_mm);
    CHECK(a.geometry.pp().ares == b.geometry.pp().ares);
    CHECK(a.geometry.pp().amin == b.geometry.pp().amin);
    CHECK(a.geometry.pp().amax == b.geometry.pp().amax);
    CHECK(a.geometry.pp().afrt == b.geometry.pp().afrt);
    CHECK(a.geometry.pp().scan_rpm == b.geometry.pp().scan_rpm);
    CHECK(same_bits(a.geometry.scan_period_s(), b.geometry.scan_period_s()));
    CHECK(a.epoch_ns == b.epoch_ns);
    REQUIRE(a.scans.size() == b.scans.size());
    for (std::size_t i = 0; i < a.scans.size(); ++i) {
        CHECK(a.scans[i].seq == b.scans[i].seq);
        CHECK(same_bits(a.scans[i].stamp_s, b.scans[i].stamp_s));
    }
    CHECK(same_bits(a.range_m, b.range_m));
    CHECK(same_bits(a.intensity, b.intensity));
    CHECK(same_bits(a.time_s, b.time_s));
    CHECK(same_bits(a.pan_rad, b.pan_rad));
    CHECK(same_bits(a.pan_sigma_rad, b.pan_sigma_rad));
    CHECK(same_bits(a.tilt_rad, b.tilt_rad));
}

// A file taken apart, so a test can edit the header or payload and put it back together with a
// correct checksum (and so be sure the reader rejects the edit itself, not the checksum).
struct Parts {
    std::vector<std::string> header;  // lines after the magic, without "data"
    std::string payload;
};

Parts split(const std::string& file) {
    Parts p;
    std::size_t at = file.find('\n') + 1;
    for (;;) {
        const std::size_t end = file.find('\n', at);
        const std::string line = file.substr(at, end - at);
        at = end + 1;
        if (line.rfind("data ", 0) == 0) {
            const auto n = std::stoull(line.substr(5));
            p.payload = file.substr(at, n);
            return p;
        }
        p.header.push_back(line);
    }
}

std::string join(const Parts& p, const std::string& magic = "R2DSWEEP 1", std::optional<std::uint64_t> data_bytes = {}) {
    std::string file = magic + "\n";
    for (const auto& l : p.header) file += l + "\n";
    file += "data " + std::to_string(data_bytes.value_or(p.payload.size())) + "\n" + p.payload;
    char trailer[32];
    std::snprintf(trailer, sizeof trailer, "crc32 %08x\n",
                  sweep_file_crc32(std::as_bytes(std::span(file.data(), file.size()))));
    return file + trailer;
}

// Replaces (or with an empty replacement, removes) the header line of `key`.
Parts with_line(Parts p, const std::string& key, const std::optional<std::string>& line) {
    for (auto it = p.header.begin(); it != p.header.end(); ++it)
        if (it->substr(0, it->find(' ')) == key) {
            if (line) *it = *line;
            else p.header.erase(it);
            return p;
        }
    FAIL("no header key " << key);
    return p;
}

// A stream buffer that hands out at most `chunk` bytes per underflow: a pipe or socket.
class ChunkedBuf : public std::streambuf {
public:
    ChunkedBuf(std::string data, std::size_t chunk) : data_(std::move(data)), chunk_(chunk) {}

protected:
    int_type underflow() override {
        if (gptr() < egptr()) return traits_type::to_int_type(*gptr());
        if (pos_ >= data_.size()) return traits_type::eof();
        const std::size_t n = std::min(chunk_, data_.size() - pos_);
        char* base = data_.data() + pos_;
        setg(base, base, base + n);
        pos_ += n;
        return traits_type::to_int_type(*gptr());
    }

private:
    std::string data_;
    std::size_t chunk_;
    std::size_t pos_ = 0;
};

}  // namespace

TEST_CASE("sweep file round trip: arrays, geometry and epoch bit-exact, meta and truth intact") {
    const Sweep sweep = tiny_sweep();
    REQUIRE(sweep.check());
    const SweepFileMeta meta = busy_meta();
    const std::string file = encode(sweep, meta);
    CHECK(file.rfind("R2DSWEEP 1\n", 0) == 0);

    const SweepReadResult r = decode(file);
    INFO(r.error);
    REQUIRE(r.sweep);
    CHECK(r.error.empty());
    require_same(sweep, *r.sweep);
    CHECK(r.meta.source == meta.source);
    CHECK(r.meta.created_utc == meta.created_utc);
    CHECK(r.meta.device == meta.device);
    CHECK(r.meta.notes == meta.notes);
    REQUIRE(r.meta.truth);
    const RigInstallation& a = *meta.truth;
    const RigInstallation& b = *r.meta.truth;
    CHECK(same_bits(a.alpha_rad, b.alpha_rad));
    CHECK(same_bits(a.gamma_rad, b.gamma_rad));
    CHECK(same_bits(a.psi_rad, b.psi_rad));
    CHECK(same_bits(a.range_offset_m, b.range_offset_m));
    CHECK(same_bits(a.latency_s, b.latency_s));
    CHECK(same_bits(a.tilt_zero_error_rad, b.tilt_zero_error_rad));
    for (int i = 0; i < 3; ++i) {
        CHECK(same_bits(a.t_m[i], b.t_m[i]));
        CHECK(same_bits(a.tilt_lever_arm_m[i], b.tilt_lever_arm_m[i]));  // −0.0 stays −0.0
        CHECK(same_bits(a.tilt_axis[i], b.tilt_axis[i]));
    }

    SECTION("without meta: no truth, empty strings, no notes") {
        const SweepReadResult plain = decode(encode(sweep));
        REQUIRE(plain.sweep);
        CHECK_FALSE(plain.meta.truth);
        CHECK(plain.meta.source.empty());
        CHECK(plain.meta.notes.empty());
    }
    SECTION("an empty sweep (no scans) round-trips") {
        Sweep empty;
        empty.geometry = tiny_geometry();
        const SweepReadResult e = decode(encode(empty));
        INFO(e.error);
        REQUIRE(e.sweep);
        CHECK(e.sweep->scan_count() == 0);
    }
    SECTION("a stream delivering 1, 7 or 4096 bytes at a time reads the same") {
        for (const std::size_t chunk : {std::size_t{1}, std::size_t{7}, std::size_t{4096}}) {
            ChunkedBuf buf(file, chunk);
            std::istream in(&buf);
            const SweepReadResult c = read_sweep(in);
            INFO("chunk " << chunk << ": " << c.error);
            REQUIRE(c.sweep);
            require_same(sweep, *c.sweep);
        }
    }
    SECTION("two files in one stream: each read stops after its checksum") {
        std::istringstream in(file + encode(sweep));
        const SweepReadResult one = read_sweep(in), two = read_sweep(in), three = read_sweep(in);
        CHECK(one.sweep);
        CHECK(two.sweep);
        CHECK_FALSE(two.meta.truth);
        CHECK_FALSE(three.sweep);
        CHECK(three.error.find("empty input") != std::string::npos);
    }
}

TEST_CASE("sweep file: scan times that had not settled are written and read back, settled ones leave no key") {
    Sweep sweep = tiny_sweep();
    CHECK(encode(sweep, {}).find("scan_times_settled") == std::string::npos);
    REQUIRE(decode(encode(sweep, {})).sweep->scan_times_settled);
    sweep.scan_times_settled = false;
    const std::string file = encode(sweep, {});
    CHECK(file.find("\nscan_times_settled false\n") != std::string::npos);
    const SweepReadResult r = decode(file);
    INFO(r.error);
    REQUIRE(r.sweep);
    CHECK_FALSE(r.sweep->scan_times_settled);
}

TEST_CASE("a synthetic 360 degree sweep with its truth round-trips bit-exactly") {
    RigInstallation truth;
    truth.alpha_rad = deg(2.5);
    truth.gamma_rad = deg(-0.4);
    truth.t_m = {0.015, -0.02, 0.0};
    truth.range_offset_m = 0.008;
    const Sweep sweep = test::sweep_of(test::analysis_room(), truth, 10.0);
    SweepFileMeta meta;
    meta.truth = truth;
    const std::string file = encode(sweep, meta);
    CHECK(file.size() > static_cast<std::size_t>(sweep.ray_count()) * 42);
    const SweepReadResult r = decode(file);
    INFO(r.error);
    REQUIRE(r.sweep);
    require_same(sweep, *r.sweep);
    REQUIRE(r.meta.truth);
    CHECK(same_bits(r.meta.truth->alpha_rad, truth.alpha_rad));
    CHECK(same_bits(r.meta.truth->t_m.y(), truth.t_m.y()));
}

TEST_CASE("truncation anywhere gives an error naming the region") {
    const std::string file = encode(tiny_sweep(), busy_meta());
    const std::size_t data_line = file.find("\ndata ") + 1;
    const std::size_t payload = file.find('\n', data_line) + 1;
    const std::size_t trailer = file.rfind("crc32 ");
    for (std::size_t n = 0; n < file.size(); ++n) {
        const SweepReadResult r = decode(file.substr(0, n));
        INFO("truncated to " << n << " of " << file.size() << " bytes: " << r.error);
        REQUIRE_FALSE(r.sweep);
        REQUIRE_FALSE(r.error.empty());
        if (n == 0) CHECK(r.error.find("empty input") != std::string::npos);
        else if (n < data_line) CHECK(r.error.find("line ") != std::string::npos);
        else if (n >= payload && n < trailer) CHECK(r.error.find("truncated in the data") != std::string::npos);
        else if (n >= trailer) CHECK(r.error.find("checksum") != std::string::npos);
    }
    // The region is named: the first array, an array in the middle, the last one.
    const auto region_at = [&](std::size_t payload_bytes) { return decode(file.substr(0, payload + payload_bytes)).error; };
    CHECK(region_at(3).find("array scan_seq") != std::string::npos);
    CHECK(region_at(48 + 33 * 8 + 5).find("array time_s") != std::string::npos);
    CHECK(region_at(48 + 33 * 8 * 5 + 1).find("array intensity") != std::string::npos);
}

TEST_CASE("every single-bit flip is caught") {
    const std::string file = encode(tiny_sweep(), busy_meta());
    int caught = 0, checksum = 0;
    for (std::size_t byte = 0; byte < file.size(); ++byte)
        for (int bit = 0; bit < 8; ++bit) {
            std::string bad = file;
            bad[byte] = static_cast<char>(bad[byte] ^ (1 << bit));
            const SweepReadResult r = decode(bad);
            INFO("byte " << byte << " bit " << bit);
            REQUIRE_FALSE(r.sweep);
            REQUIRE_FALSE(r.error.empty());
            ++caught;
            checksum += r.error.find("checksum") != std::string::npos ? 1 : 0;
        }
    CHECK(caught == static_cast<int>(file.size()) * 8);
    // Flips in the payload leave the header parseable: the CRC is what catches them.
    CHECK(checksum > static_cast<int>(split(file).payload.size()) * 8);
}

TEST_CASE("header damage: magic, version, keys and values, each with its own message") {
    const Parts good = split(encode(tiny_sweep(), busy_meta()));
    REQUIRE(decode(join(good)).sweep);

    struct Case {
        const char* legend;
        std::string file;
        const char* error;  // a fragment the message must contain
    };
    const std::uint64_t payload = good.payload.size();
    std::vector<Case> cases{
        {"no magic", join(good, "R2DSCAN 1"), "not a sweep file"},
        {"binary garbage", std::string(200, '\x9c'), "not a sweep file"},
        {"magic without version", join(good, "R2DSWEEP"), "has no version"},
        {"version not a number", join(good, "R2DSWEEP 1x"), "is not a number"},
        {"future version", join(good, "R2DSWEEP 2"), "unsupported sweep file version 2"},
        {"version 0", join(good, "R2DSWEEP 0"), "unsupported sweep file version 0"},
        {"unknown key", join([&] { auto p = good; p.header.push_back("colour blue"); return p; }()), "unknown key \"colour\""},
        {"unknown truth key", join([&] { auto p = good; p.header.push_back("truth.beta_rad 0"); return p; }()),
         "unknown key \"truth.beta_rad\""},
        {"duplicate key", join([&] { auto p = good; p.header.push_back("ares 1440"); return p; }()), "duplicate key \"ares\""},
        {"duplicate note", join([&] { auto p = good; p.header.push_back("note.room again"); return p; }()),
         "duplicate key \"note.room\""},
        {"note without name", join([&] { auto p = good; p.header.push_back("note. x"); return p; }()), "note key without a name"},
        {"empty key", join([&] { auto p = good; p.header.push_back(" 12"); return p; }()), "empty key"},
        {"carriage return", join([&] { auto p = good; p.header[0] += "\r"; return p; }()), "control character"},
        {"ares not a number", join(with_line(good, "ares", "ares many")), "ares: \"many\" is not a 32-bit integer"},
        {"ares overflows", join(with_line(good, "ares", "ares 99999999999")), "is not a 32-bit integer"},
        {"ares fraction", join(with_line(good, "ares", "ares 1440.5")), "is not a 32-bit integer"},
        {"ares zero", join(with_line(good, "ares", "ares 0")), "geometry: ARES must be positive"},
        {"afrt outside", join(with_line(good, "afrt", "afrt 600")), "geometry: AFRT must lie in AMIN..AMAX"},
        {"settled not a bool", join([&] { auto p = good; p.header.push_back("scan_times_settled maybe"); return p; }()),
         "scan_times_settled: \"maybe\" is neither true nor false"},
        {"period NaN", join(with_line(good, "scan_period_s", "scan_period_s nan")), "scan_period_s: \"nan\" is not a finite number > 0"},
        {"period negative", join(with_line(good, "scan_period_s", "scan_period_s -0.025")), "is not a finite number > 0"},
        {"epoch text", join(with_line(good, "epoch_ns", "epoch_ns now")), "epoch_ns: \"now\" is not a 64-bit integer"},
        {"negative scans", join(with_line(good, "scans", "scans -3")), "scans: \"-3\" is not a non-negative integer"},
        {"steps wrong", join(with_line(good, "steps", "steps 12")), "steps 12 does not match amax - amin + 1 = 11"},
        {"truth NaN", join(with_line(good, "truth.alpha_rad", "truth.alpha_rad nan")), "truth.alpha_rad: \"nan\" is not a finite number"},
        {"truth vector short", join(with_line(good, "truth.t_m", "truth.t_m 0.1 0.2")), "truth.t_m: \"0.1 0.2\" needs 3 numbers"},
        {"truth axis zero", join(with_line(good, "truth.tilt_axis", "truth.tilt_axis 0 0 0")), "truth.tilt_axis is zero"},
        {"truth incomplete", join(with_line(good, "truth.latency_s", std::nullopt)), "truth is incomplete: missing key \"truth.latency_s\""},
        {"data not a number", [&] {
             std::string f = join(good);
             const std::size_t at = f.find("\ndata ") + 6;
             return f.replace(at, f.find('\n', at) - at, "lots");
         }(), "data: \"lots\" is not a byte count"},
        {"data size differs", join(good, "R2DSWEEP 1", payload + 8), "data declares"},
        {"no data line", [&] { std::string f = "R2DSWEEP 1\n"; for (const auto& l : good.header) f += l + "\n"; return f; }(),
         "truncated in the header"},
        {"endless line", "R2DSWEEP 1\nsource " + std::string(10000, 'x'), "longer than 4096 bytes"},
        {"bad trailer", [&] { std::string f = join(good); f.replace(f.rfind("crc32 "), 5, "adler"); return f; }(),
         "is not a \"crc32 <8 hex digits>\" line"},
        {"wrong checksum", [&] { std::string f = join(good); f[f.size() - 2] = f[f.size() - 2] == '0' ? '1' : '0'; return f; }(),
         "checksum mismatch"},
    };
    for (const char* key : {"dmin_mm", "dmax_mm", "ares", "amin", "amax", "afrt", "scan_rpm", "scan_period_s", "epoch_ns",
                            "scans", "steps"})
        cases.push_back({key, join(with_line(good, key, std::nullopt)), ""});
    for (const auto& c : cases) {
        const SweepReadResult r = decode(c.file);
        INFO(c.legend << ": " << r.error);
        CHECK_FALSE(r.sweep);
        REQUIRE_FALSE(r.error.empty());
        if (*c.error != '\0') CHECK(r.error.find(c.error) != std::string::npos);
        else if (r.error.find("missing key") == std::string::npos) FAIL("expected a missing key message");
    }
}

TEST_CASE("absurd sizes are refused or found out as truncation without allocating them") {
    const Parts good = split(encode(tiny_sweep()));
    SECTION("10^12 scans: above the limit, refused from the header") {
        const Parts p = with_line(good, "scans", "scans 1000000000000");
        const SweepReadResult r = decode(join(p, "R2DSWEEP 1", 1'000'000'000'000ULL * (16 + 11 * 42)));
        INFO(r.error);
        CHECK_FALSE(r.sweep);
        CHECK(r.error.find("exceeds the limit") != std::string::npos);
    }
    SECTION("10^8 scans of 11 steps (46 GB claimed) with a 1 kB payload: truncation, memory as read") {
        const Parts p = with_line(good, "scans", "scans 100000000");
        const SweepReadResult r = decode(join(p, "R2DSWEEP 1", 100'000'000ULL * (16 + 11 * 42)));
        INFO(r.error);
        CHECK_FALSE(r.sweep);
        CHECK(r.error.find("truncated in the data (array scan_seq") != std::string::npos);
    }
    SECTION("a data size that overflows 64 bits is not a byte count") {
        std::string f = join(good);
        const std::size_t at = f.find("\ndata ") + 6;
        f.replace(at, f.find('\n', at) - at, "99999999999999999999999");
        CHECK(decode(f).error.find("is not a byte count") != std::string::npos);
    }
}

TEST_CASE("payloads that fail Sweep::check are refused with the check's message") {
    const Sweep sweep = tiny_sweep();
    struct Case {
        const char* legend;
        void (*damage)(Sweep&);
        const char* error;
    };
    const Case cases[] = {
        {"NaN ray time", [](Sweep& s) { s.time_s[5] = kNaN; }, "time_s of ray 5"},
        {"infinite pan", [](Sweep& s) { s.pan_rad[6] = std::numeric_limits<double>::infinity(); }, "pan_rad of ray 6"},
        {"NaN tilt", [](Sweep& s) { s.tilt_rad[7] = kNaN; }, "tilt_rad of ray 7"},
        {"negative pan sigma", [](Sweep& s) { s.pan_sigma_rad[8] = -1e-6; }, "pan_sigma_rad of ray 8"},
        {"negative range", [](Sweep& s) { s.range_m[9] = -1.0; }, "range_m of ray 9"},
        {"NaN stamp", [](Sweep& s) { s.scans[1].stamp_s = kNaN; }, "stamp_s of scan 1"},
        {"pan reversal", [](Sweep& s) { s.pan_rad[s.index(2, 540)] = 0.0; }, "reverses the pan direction"},
    };
    // The writer refuses such a sweep, so the damage goes into the payload bytes directly.
    const Parts good = split(encode(sweep));
    for (const Case& c : cases) {
        Sweep bad = sweep;
        c.damage(bad);
        CHECK_THROWS_AS(encode(bad), std::invalid_argument);
        Parts p = good;
        std::string payload;
        {
            // Re-encode the arrays by hand in file order (little-endian host).
            const auto add = [&](const void* data, std::size_t bytes) { payload.append(static_cast<const char*>(data), bytes); };
            for (const auto& s : bad.scans) add(&s.seq, 8);
            for (const auto& s : bad.scans) add(&s.stamp_s, 8);
            for (const Eigen::ArrayXd* a : {&bad.range_m, &bad.time_s, &bad.pan_rad, &bad.pan_sigma_rad, &bad.tilt_rad})
                add(a->data(), static_cast<std::size_t>(a->size()) * 8);
            add(bad.intensity.data(), static_cast<std::size_t>(bad.intensity.size()) * 2);
        }
        REQUIRE(payload.size() == good.payload.size());
        p.payload = payload;
        const SweepReadResult r = decode(join(p));
        INFO(c.legend << ": " << r.error);
        CHECK_FALSE(r.sweep);
        CHECK(r.error.find("invalid sweep") != std::string::npos);
        CHECK(r.error.find(c.error) != std::string::npos);
    }
}

TEST_CASE("the writer refuses what the format cannot carry and reports a failed stream") {
    const Sweep sweep = tiny_sweep();
    SweepFileMeta meta;
    meta.source = "two\nlines";
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta = {};
    meta.notes = {{"has space", "x"}};
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta.notes = {{"", "x"}};
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta.notes = {{"k", "a\rb"}};
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta.notes = {{"k", "1"}, {"k", "2"}};
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta = {};
    meta.truth = RigInstallation{};
    meta.truth->alpha_rad = kNaN;
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);
    meta.truth->alpha_rad = 0.0;
    meta.truth->tilt_axis.setZero();
    CHECK_THROWS_AS(encode(sweep, meta), std::invalid_argument);

    std::ostringstream broken;
    broken.setstate(std::ios::badbit);
    CHECK_THROWS_AS(write_sweep(broken, sweep), std::runtime_error);
}

TEST_CASE("sweep_file_crc32 is zlib's CRC-32") {
    const std::string check = "123456789";
    CHECK(sweep_file_crc32(std::as_bytes(std::span(check.data(), check.size()))) == 0xCBF43926U);
    CHECK(sweep_file_crc32({}) == 0U);
    // Incremental equals one pass, at every split.
    const std::string text = "The quick brown fox jumps over the lazy dog";
    const auto bytes = std::as_bytes(std::span(text.data(), text.size()));
    CHECK(sweep_file_crc32(bytes) == 0x414FA339U);
    for (std::size_t cut = 0; cut <= text.size(); ++cut)
        CHECK(sweep_file_crc32(bytes.subspan(cut), sweep_file_crc32(bytes.first(cut))) == 0x414FA339U);
}
