// Lines that read like a command echo inside a block: the decoder decides a line by its
// position in the block, so a data, timestamp or info line that happens to look like an echo
// (with a valid checksum) is kept, and a block really cut short by the next echo still is
// reported as truncated without losing the next block.
#include "scip_test_util.hpp"

#include <catch2/catch.hpp>

#include <array>
#include <optional>

using namespace r2d::scip;
using namespace r2d::scip::test;

namespace {

/// What the decoder takes for an echo: a known command with its exact body length, numeric
/// scan parameters, printable characters.
bool reads_as_echo(std::string_view line) {
    if (line.size() < 2) return false;
    for (const char c : line)
        if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7E) return false;
    const ParsedRequest p = parse_request(line);
    if (p.command == Command::unknown || p.body.size() != body_length(p.command)) return false;
    return !is_scan_command(p.command) || p.scan.has_value();
}

/// Characters of the encoding (0x30..0x6F) that are also allowed in a tag.
constexpr std::string_view kFiller = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ@_abcdefghijklmno";

/// Echo bodies made of encoding characters only (';' is 0x3B), so that they can be data.
constexpr std::array<std::string_view, 16> kTaggedPrefixes = {
    "CR00;", "TM1;", "HS1;", "BM;", "QT;", "RS;", "TM0;", "TM2;", "VV;", "PP;", "II;",
    "SS115200;", "HS0;", "CR03;", "GD0000108001;", "MD0000108001000;",
};

/// An untagged echo of `length` characters whose last character is the checksum of the rest,
/// found by varying its digits; nullopt when none exists for that length.
std::optional<std::string> untagged_lookalike(std::size_t length, unsigned variant) {
    const char* templ = nullptr;
    if (length == 4) templ = "CR%02u";
    else if (length == 12) templ = "GD%04u%04u%02u";
    else if (length == 15) templ = "MS%04u%04u%02u%01u%02u";
    if (!templ) return std::nullopt;
    for (unsigned k = 0; k < 100000; ++k) {
        const unsigned x = (k + variant * 7919u) % 100000u;
        char buf[32];
        if (length == 4) std::snprintf(buf, sizeof buf, templ, x % 100);
        else if (length == 12) std::snprintf(buf, sizeof buf, templ, x % 500, 500 + x % 581, (x / 7) % 100);
        else std::snprintf(buf, sizeof buf, templ, x % 500, 500 + x % 581, (x / 7) % 100, (x / 3) % 10, (x / 11) % 100);
        std::string line(buf);
        if (line.size() != length) continue;
        if (checksum(std::string_view(line).substr(0, length - 1)) == line.back() && reads_as_echo(line)) return line;
    }
    return std::nullopt;
}

/// A data line (payload of `payload_chars` encoding characters + its checksum) that reads as an
/// echo; `variant` picks among the possible shapes.
std::string lookalike_line(std::size_t payload_chars, unsigned variant) {
    std::vector<std::string> options;
    if (auto u = untagged_lookalike(payload_chars + 1, variant)) options.push_back(*u);
    for (std::string_view prefix : kTaggedPrefixes) {
        if (prefix.size() > payload_chars) continue;
        std::string payload(prefix);
        for (std::size_t i = payload.size(); i < payload_chars; ++i)
            payload += kFiller[(i * 31 + variant * 17) % kFiller.size()];
        options.push_back(payload + checksum(payload));
    }
    REQUIRE(!options.empty());
    std::string line = options[variant % options.size()];
    REQUIRE(reads_as_echo(line));
    return line;
}

/// Characters per value of a scan command.
std::size_t chars_per_value(Command c) {
    return static_cast<std::size_t>(distance_width(c)) + (has_intensity(c) ? 3u : 0u);
}

/// The values a run of data characters decodes to.
void decode_chars(std::string_view chars, Command c, std::vector<std::uint32_t>& ranges,
                  std::vector<std::uint32_t>& intensities) {
    const auto w = static_cast<std::size_t>(distance_width(c));
    const std::size_t per = chars_per_value(c);
    ranges.clear();
    intensities.clear();
    for (std::size_t at = 0; at + per <= chars.size(); at += per) {
        ranges.push_back(*decode(chars.substr(at, w)));
        if (has_intensity(c)) intensities.push_back(*decode(chars.substr(at + w, 3)));
    }
}

/// One scan block as the sensor would send it, with its expected decode.
struct Block {
    std::string bytes;
    std::string echo;
    std::uint32_t stamp = 0;
    std::vector<std::uint32_t> ranges, intensities;
};

std::string scan_echo(Command c, unsigned start, unsigned end, unsigned cluster) {
    char buf[32];
    if (is_continuous(c))
        std::snprintf(buf, sizeof buf, "%s%04u%04u%02u000", std::string(symbol(c)).c_str(), start, end, cluster);
    else
        std::snprintf(buf, sizeof buf, "%s%04u%04u%02u", std::string(symbol(c)).c_str(), start, end, cluster);
    return buf;
}

/// A block whose data characters are `chars` (a whole number of values).
Block block_of_chars(Command c, unsigned start, unsigned end, unsigned cluster, std::uint32_t stamp,
                     std::string_view chars) {
    Block b;
    b.echo = scan_echo(c, start, end, cluster);
    b.stamp = stamp;
    decode_chars(chars, c, b.ranges, b.intensities);
    const Status st = is_continuous(c) ? Status::of('9', '9') : Status::of('0', '0');
    b.bytes = scan_block(b.echo, st, stamp, b.ranges, b.intensities, distance_width(c));
    return b;
}

/// Random data characters that decode to realistic values (or any value when `full_range`).
std::string random_chars(std::size_t values, Command c, std::mt19937& rng, bool full_range) {
    const int w = distance_width(c);
    std::uniform_int_distribution<std::uint32_t> realistic(23, w == 2 ? 4095u : 60000u);
    std::uniform_int_distribution<std::uint32_t> any(0, max_encodable(w));
    std::uniform_int_distribution<std::uint32_t> intensity(0, max_encodable(3));
    std::string out;
    for (std::size_t i = 0; i < values; ++i) {
        encode(full_range ? any(rng) : realistic(rng), w, out);
        if (has_intensity(c)) encode(intensity(rng), 3, out);
    }
    return out;
}

/// A block of `values` values whose last data line is `line` (an echo look-alike): the data
/// characters end with the line's payload.
Block lookalike_block(Command c, unsigned start, unsigned end, unsigned cluster, std::size_t values,
                      const std::string& line, std::mt19937& rng) {
    const std::size_t total = values * chars_per_value(c);
    const std::size_t payload = line.size() - 1;
    REQUIRE(total % kDataLineChars == payload);
    std::string chars = random_chars(values, c, rng, false);
    chars.replace(total - payload, payload, line, 0, payload);
    Block b = block_of_chars(c, start, end, cluster, static_cast<std::uint32_t>(rng() & 0xFFFFFF), chars);
    // The construction is what it claims: the block's last data line is the look-alike.
    const auto lines = lines_of(b.bytes);
    REQUIRE(lines.size() >= 5);
    REQUIRE(lines[lines.size() - 2] == line);
    return b;
}

/// Steps of a scan with `values` values of `cluster` steps, the last cluster partial when the
/// step count allows; {start, end} inside 0..1080, or nullopt.
std::optional<std::pair<unsigned, unsigned>> steps_for(std::size_t values, unsigned cluster, unsigned salt) {
    const std::size_t full = values * cluster;
    std::size_t partial = values > 1 || cluster > 1 ? salt % cluster : 0;
    if (full > 1081) partial = std::max(partial, full - 1081);
    if (partial >= cluster) return std::nullopt;
    const std::size_t steps = full - partial;
    const auto start = static_cast<unsigned>((salt * 37u) % (1081 - steps + 1));
    return std::make_pair(start, static_cast<unsigned>(start + steps - 1));
}

/// Value counts of a scan with this cluster whose last line is short enough to be an echo.
std::vector<std::size_t> lookalike_value_counts(Command c, unsigned cluster) {
    const std::size_t max_values = (1081 + cluster - 1) / cluster;
    std::vector<std::size_t> fit;
    for (std::size_t v = 1; v <= max_values; ++v) {
        const std::size_t tail = v * chars_per_value(c) % kDataLineChars;
        if (tail >= 3 && tail + 1 <= 48) fit.push_back(v);
    }
    if (fit.size() <= 3) return fit;
    return {fit.front(), fit[fit.size() / 2], fit.back()};
}

void check_decodes_to(const Decoded& d, const std::vector<Block>& blocks) {
    INFO((d.errors.empty() ? std::string("no errors") : describe(d.errors.front())));
    REQUIRE(d.errors.empty());
    REQUIRE(d.replies.size() == blocks.size());
    for (std::size_t i = 0; i < blocks.size(); ++i) {
        CAPTURE(i, blocks[i].echo);
        CHECK(d.replies[i].kind == ReplyKind::scan);
        CHECK(d.replies[i].echo == blocks[i].echo);
        CHECK(d.replies[i].timestamp_ms == blocks[i].stamp);
        CHECK(d.replies[i].ranges_mm == blocks[i].ranges);
        CHECK(d.replies[i].intensities == blocks[i].intensities);
    }
}

/// Monte Carlo generation, kept cheap: data characters drawn directly, the block framed from
/// them (64 characters and a checksum per line), the expected values decoded from them.
struct FastBlocks {
    std::mt19937_64 rng{20240611};
    std::uint64_t bits = 0;
    int bits_left = 0;

    char random_char() {
        if (bits_left < 6) {
            bits = rng();
            bits_left = 64;
        }
        const char c = static_cast<char>(0x30 + (bits & 0x3F));
        bits >>= 6;
        bits_left -= 6;
        return c;
    }
    void append_value(std::string& out, std::uint32_t v, int width) {
        for (int k = width - 1; k >= 0; --k) out += static_cast<char>(0x30 + ((v >> (6 * k)) & 0x3F));
    }
    std::string chars(std::size_t values, Command c, bool full_range) {
        const int w = distance_width(c);
        std::string out;
        out.reserve(values * chars_per_value(c));
        for (std::size_t i = 0; i < values; ++i) {
            if (full_range) {
                for (int k = 0; k < w; ++k) out += random_char();
            } else {
                append_value(out, static_cast<std::uint32_t>(23 + rng() % ((w == 2 ? 4095u : 60000u) - 22)), w);
            }
            if (has_intensity(c))
                for (int k = 0; k < 3; ++k) out += random_char();
        }
        return out;
    }
    static void expected_values(std::string_view chars, Command c, Block& b) {
        const auto w = static_cast<std::size_t>(distance_width(c));
        const std::size_t per = chars_per_value(c);
        auto value = [&](std::size_t at, std::size_t n) {
            std::uint32_t v = 0;
            for (std::size_t k = 0; k < n; ++k) v = (v << 6) | static_cast<std::uint32_t>(chars[at + k] - 0x30);
            return v;
        };
        b.ranges.clear();
        b.intensities.clear();
        for (std::size_t at = 0; at + per <= chars.size(); at += per) {
            b.ranges.push_back(value(at, w));
            if (has_intensity(c)) b.intensities.push_back(value(at + w, 3));
        }
    }
    static void frame(std::string_view chars, Command c, Block& b) {
        b.bytes = b.echo;
        b.bytes += '\n';
        append_status_line(b.bytes, is_continuous(c) ? Status::of('9', '9') : Status::of('0', '0'));
        append_timestamp_line(b.bytes, b.stamp);
        for (std::size_t at = 0; at < chars.size(); at += kDataLineChars) {
            const std::string_view line = chars.substr(at, kDataLineChars);
            b.bytes += line;
            b.bytes += checksum(line);
            b.bytes += '\n';
        }
        b.bytes += '\n';
    }
};

/// A whole reply block for `echo`: a scan block for a scan echo, else a status reply.
std::string reply_block_for(const std::string& echo) {
    const ParsedRequest p = parse_request(echo);
    if (!is_scan_command(p.command)) return status_block(echo, Status::of('0', '4'));
    const unsigned cluster = std::max<unsigned>(p.scan->cluster, 1);
    const std::size_t values = (p.scan->end_step - p.scan->start_step + cluster) / cluster;
    const Status st = is_continuous(p.command) ? Status::of('9', '9') : Status::of('0', '0');
    return scan_block(echo, st, 5, test_ranges(values, 3), {}, distance_width(p.command));
}

constexpr std::array<Command, 6> kScanCommands = {Command::md, Command::ms, Command::me,
                                                  Command::gd, Command::gs, Command::ge};

}  // namespace

TEST_CASE("a last data line that reads as an echo is data, for every cluster count and scan command",
          "[scip][decoder][lookalike]") {
    for (const Command c : kScanCommands) {
        CAPTURE(symbol(c));
        std::mt19937 rng(static_cast<std::uint32_t>(c) + 100);
        std::vector<Block> blocks;
        std::string stream;
        unsigned variant = 0;
        for (unsigned cluster = 1; cluster <= 99; ++cluster) {
            const auto counts = lookalike_value_counts(c, cluster);
            REQUIRE(!counts.empty());
            for (const std::size_t values : counts) {
                const auto steps = steps_for(values, cluster, variant);
                REQUIRE(steps);
                const std::string line = lookalike_line(values * chars_per_value(c) % kDataLineChars, variant++);
                blocks.push_back(lookalike_block(c, steps->first, steps->second, cluster, values, line, rng));
                stream += blocks.back().bytes;
                // An ordinary block of the same scan after it: not lost either.
                blocks.push_back(block_of_chars(c, steps->first, steps->second, cluster,
                                                blocks.back().stamp + 25, random_chars(values, c, rng, false)));
                stream += blocks.back().bytes;
            }
        }
        check_decodes_to(decode_all(stream), blocks);
        check_decodes_to(decode_bytewise(stream), blocks);
        for (std::uint32_t seed : {1u, 2u, 3u}) check_decodes_to(decode_random_chunks(stream, seed, 131), blocks);
    }
}

TEST_CASE("timestamp and info lines that read as an echo are kept by their position", "[scip][decoder][lookalike]") {
    auto with_checksum = [](std::string payload) { return payload + checksum(payload); };
    SECTION("a TM1 timestamp and a scan timestamp") {
        for (const char* payload : {"TM1;", "BM;0", "QT;A", "RS;o"}) {
            const std::string stamp_line = with_checksum(payload);
            CAPTURE(stamp_line);
            REQUIRE(reads_as_echo(stamp_line));
            const std::uint32_t stamp = *decode(payload);
            const std::string tm1 = "TM1\n00P\n" + stamp_line + "\n\n";
            std::string scan = scan_block("GD0000000201", Status::of('0', '0'), 0, {1234, 5678, 90}, {}, 3);
            scan.replace(scan.find('\n', scan.find('\n') + 1) + 1, 5, stamp_line);
            const std::string in = tm1 + scan;
            const auto events = decode_invariant(in);
            const Decoded d = decode_all(in);
            REQUIRE(d.errors.empty());
            REQUIRE(d.replies.size() == 2);
            CHECK(d.replies[0].kind == ReplyKind::time);
            CHECK(d.replies[0].timestamp_ms == stamp);
            CHECK(d.replies[1].timestamp_ms == stamp);
            CHECK(d.replies[1].ranges_mm == std::vector<std::uint32_t>{1234, 5678, 90});
        }
    }
    SECTION("an info line") {
        const std::string line = "BM;A:B;" + std::string(1, checksum("BM;A:B"));
        REQUIRE(reads_as_echo(line));
        const std::string in = "VV\n00P\n" + line + "\nVEND:x;" + checksum("VEND:x") + "\n\n";
        const auto events = decode_invariant(in);
        const Decoded d = decode_all(in);
        REQUIRE(d.errors.empty());
        REQUIRE(d.replies.size() == 1);
        REQUIRE(d.replies[0].info.size() == 2);
        CHECK(d.replies[0].info[0].key == "BM;A");
        CHECK(d.replies[0].info[0].value == "B");
    }
}

TEST_CASE("a block cut short by an echo of exactly the expected last-line length is still recovered",
          "[scip][decoder][lookalike]") {
    // The next block's echo arrives where the last data line was due, has that line's length
    // and, by chance, a valid checksum: the status line after it shows it was an echo.
    std::mt19937 rng(7);
    for (const std::size_t echo_length : {4u, 12u, 15u}) {
        for (unsigned variant = 0; variant < 5; ++variant) {
            const auto echo = untagged_lookalike(echo_length, variant);
            REQUIRE(echo);
            CAPTURE(*echo);
            // MD block whose data ends with a line of echo_length - 1 characters, after one full line.
            const std::size_t payload = echo_length - 1;
            std::size_t values = 0;
            for (std::size_t v = 22; v < 400; ++v)
                if (v * 3 % kDataLineChars == payload && v * 3 > kDataLineChars) { values = v; break; }
            REQUIRE(values > 0);
            const Block first = block_of_chars(Command::md, 0, static_cast<unsigned>(values - 1), 1, 100,
                                               random_chars(values, Command::md, rng, false));
            // Cut it before its last data line: the echo comes instead, then its block.
            const auto lines = lines_of(first.bytes);
            std::string cut;
            for (std::size_t i = 0; i + 2 < lines.size(); ++i) cut += lines[i] + "\n";
            const std::string next = reply_block_for(*echo);
            const Command next_cmd = parse_request(*echo).command;
            const std::string in = cut + next;
            const auto events = decode_invariant(in);
            const Decoded d = decode_all(in);
            REQUIRE(d.errors.size() == 1);
            CHECK(d.errors[0].kind == DecodeErrorKind::truncated_block);
            CHECK(d.errors[0].echo == first.echo);
            CHECK(d.errors[0].discarded_bytes == cut.size());
            REQUIRE(d.replies.size() == 1);
            CHECK(d.replies[0].echo == *echo);
            CHECK(d.replies[0].command == next_cmd);
        }
    }
}

TEST_CASE("Monte Carlo: random scans, none dropped", "[scip][decoder][lookalike][montecarlo]") {
    // Random commands, clusters, step ranges and values (realistic or over the whole encoding),
    // one block in eight with its short last line made an echo look-alike; streams of blocks
    // fed in random chunks. Every block must decode to exactly its values.
    constexpr int kStreams = 400;
    constexpr int kBlocksPerStream = 500;
    FastBlocks gen;
    auto& rng = gen.rng;
    std::uint64_t blocks_total = 0, lookalikes = 0, bytes_total = 0;
    Decoder dec;
    for (int s = 0; s < kStreams; ++s) {
        std::vector<Block> blocks(kBlocksPerStream);
        std::string stream;
        for (Block& block : blocks) {
            const Command c = kScanCommands[rng() % kScanCommands.size()];
            const auto cluster = static_cast<unsigned>(rng() % 4 == 0 ? rng() % 5 : rng() % 100);  // 0 is 1
            auto a = static_cast<unsigned>(rng() % 1081), e = static_cast<unsigned>(rng() % 1081);
            if (rng() % 16 == 0) { a = 0; e = 1080; }
            if (e < a) std::swap(a, e);
            const std::size_t values = (e - a + std::max(cluster, 1u)) / std::max(cluster, 1u);
            std::string chars = gen.chars(values, c, rng() % 2 == 0);
            const std::size_t tail = chars.size() % kDataLineChars;
            if (rng() % 8 == 0 && tail >= 3 && tail + 1 <= 48) {
                const std::string line = lookalike_line(tail, static_cast<unsigned>(rng()));
                chars.replace(chars.size() - tail, tail, line, 0, tail);
                ++lookalikes;
            }
            block.echo = scan_echo(c, a, e, cluster);
            block.stamp = static_cast<std::uint32_t>(rng() & 0xFFFFFF);
            FastBlocks::expected_values(chars, c, block);
            FastBlocks::frame(chars, c, block);
            stream += block.bytes;
        }
        // Random chunks, no string building per event: compare as replies complete.
        std::size_t next = 0, pos = 0, errors = 0, mismatches = 0;
        while (pos < stream.size()) {
            std::string_view chunk(stream.data() + pos, std::min<std::size_t>(1 + rng() % 700, stream.size() - pos));
            pos += chunk.size();
            while (!chunk.empty()) {
                const auto r = dec.feed(chunk);
                chunk.remove_prefix(r.consumed);
                if (r.outcome == Decoder::Outcome::error) ++errors;
                if (r.outcome != Decoder::Outcome::reply) continue;
                const Reply& rep = dec.reply();
                if (next >= blocks.size() || rep.echo != blocks[next].echo || rep.timestamp_ms != blocks[next].stamp ||
                    rep.ranges_mm != blocks[next].ranges || rep.intensities != blocks[next].intensities)
                    ++mismatches;
                ++next;
            }
        }
        INFO("stream " << s << ": " << errors << " errors, " << mismatches << " mismatches, " << next << " of "
                       << blocks.size() << " replies");
        REQUIRE(errors == 0);
        REQUIRE(mismatches == 0);
        REQUIRE(next == blocks.size());
        blocks_total += blocks.size();
        bytes_total += stream.size();
    }
    CHECK(blocks_total == static_cast<std::uint64_t>(kStreams) * kBlocksPerStream);
    CHECK(lookalikes > 1000);
    std::printf("lookalike Monte Carlo: %llu blocks (%llu with an echo look-alike last line), %.1f MB, none dropped\n",
                static_cast<unsigned long long>(blocks_total), static_cast<unsigned long long>(lookalikes),
                static_cast<double>(bytes_total) / 1e6);
}
