// Character encodings, checksum, distance classes and the 24-bit timestamp extension.
#include "r2d/scip/encoding.hpp"

#include <catch2/catch.hpp>

#include <string>

using namespace r2d::scip;

TEST_CASE("encode and decode the spec's worked values", "[scip][encoding]") {
    struct Row {
        std::uint32_t value;
        int width;
        const char* chars;
    };
    // §3: spec examples, then the derived list.
    const Row rows[] = {
        {1234, 2, "CB"},     {5432, 3, "1Dh"},  {16000000, 4, "m2@0"}, {1, 3, "001"},
        {23, 3, "00G"},      {1234, 3, "0CB"},  {60000, 3, ">YP"},     {(1u << 24) - 1, 4, "oooo"},
        {4821456, 4, "BI7@"}, {0, 2, "00"},     {4095, 2, "oo"},       {262143, 3, "ooo"},
    };
    for (const Row& row : rows) {
        CAPTURE(row.value, row.width);
        CHECK(encode(row.value, row.width) == row.chars);
        const auto back = decode(row.chars);
        REQUIRE(back.has_value());
        CHECK(*back == row.value);
    }
}

TEST_CASE("encode appends and saturates at the field's maximum", "[scip][encoding]") {
    std::string out = "x";
    encode(1234, 2, out);
    encode(5432, 3, out);
    CHECK(out == "xCB1Dh");
    CHECK(encode(4096, 2) == "oo");
    CHECK(encode(60000, 2) == "oo");
    CHECK(encode(1u << 24, 4) == "oooo");
    CHECK(encode(7, 0).empty());
    CHECK(encode(7, 5).empty());
    CHECK(max_encodable(1) == 63);
    CHECK(max_encodable(2) == 4095);
    CHECK(max_encodable(3) == 262143);
    CHECK(max_encodable(4) == 16777215);
    CHECK(max_encodable(0) == 0);
    CHECK(max_encodable(5) == 0);
}

TEST_CASE("decode rejects characters outside 0x30..0x6F and bad widths", "[scip][encoding]") {
    CHECK_FALSE(decode("").has_value());
    CHECK_FALSE(decode("00000").has_value());
    CHECK_FALSE(decode("0/0").has_value());   // 0x2F
    CHECK_FALSE(decode("0p0").has_value());   // 0x70
    CHECK_FALSE(decode("0\n").has_value());
    CHECK(decode("0").value() == 0);
    CHECK(decode("o").value() == 63);
    CHECK(is_encoded_char('0'));
    CHECK(is_encoded_char('o'));
    CHECK_FALSE(is_encoded_char('/'));
    CHECK_FALSE(is_encoded_char('p'));
}

TEST_CASE("encode/decode round trip over every 2-character value", "[scip][encoding]") {
    for (std::uint32_t v = 0; v <= 4095; ++v) {
        const std::string s = encode(v, 2);
        REQUIRE(s.size() == 2);
        REQUIRE(decode(s).value() == v);
    }
}

TEST_CASE("checksum of the spec and capture examples", "[scip][encoding]") {
    CHECK(checksum("DMIN:23") == '7');
    CHECK(checksum("VEND:Hokuyo Automatic Co.,Ltd.") == '[');
    CHECK(checksum("00") == 'P');
    CHECK(checksum("99") == 'b');
    CHECK(checksum("BI7@") == '2');
    CHECK(checksum("SERI:00903971") == ':');
    CHECK(checksum("SCSP:Initial(2400[rpm])<-Default setting by user") == '1');
    CHECK(checksum("SCSP:Initial(2400[rpm])") == 'K');
    CHECK(checksum("") == '0');
    // High bytes are summed as unsigned: 0xFF + 0x01 = 0x100 -> low 6 bits 0.
    CHECK(checksum(std::string("\xff\x01")) == '0');
}

TEST_CASE("classify_range for the UTM-30LX error codes and the edges", "[scip][encoding]") {
    constexpr std::uint32_t dmin = 23, dmax = 60000;
    CHECK(classify_range(0, dmin, dmax) == RangeClass::below_minimum);
    CHECK(classify_range(1, dmin, dmax) == RangeClass::no_object);
    CHECK(classify_range(2, dmin, dmax) == RangeClass::too_near);
    CHECK(classify_range(3, dmin, dmax) == RangeClass::measurement_error);
    CHECK(classify_range(4, dmin, dmax) == RangeClass::near_out_of_range);
    CHECK(classify_range(5, dmin, dmax) == RangeClass::other_error);
    CHECK(classify_range(6, dmin, dmax) == RangeClass::below_minimum);
    CHECK(classify_range(22, dmin, dmax) == RangeClass::below_minimum);
    CHECK(classify_range(23, dmin, dmax) == RangeClass::valid);
    CHECK(classify_range(60000, dmin, dmax) == RangeClass::valid);
    CHECK(classify_range(60001, dmin, dmax) == RangeClass::above_maximum);
    CHECK(classify_range(262143, dmin, dmax) == RangeClass::above_maximum);
    CHECK(to_string(RangeClass::no_object) == "no object in range");
    CHECK(to_string(RangeClass::valid) == "valid");
}

TEST_CASE("TimestampExtender across the 2^24 wrap", "[scip][encoding]") {
    constexpr std::uint64_t M = kTimestampModulus;
    TimestampExtender ext;
    CHECK(ext.extend(M - 50) == M - 50);
    CHECK(ext.extend(M - 25) == M - 25);
    CHECK(ext.wraps() == 0);
    CHECK(ext.extend(0) == M);        // wrapped
    CHECK(ext.wraps() == 1);
    CHECK(ext.extend(25) == M + 25);
    CHECK(ext.extend(M - 10) == M - 10);  // a straggler from before the wrap keeps its epoch
    CHECK(ext.wraps() == 1);
    CHECK(ext.extend(50) == M + 50);
    CHECK(ext.extend(40) == M + 40);  // late stamp within the epoch: no wrap
    CHECK(ext.wraps() == 1);
    CHECK(ext.extend(75) == M + 75);
    // A second wrap.
    CHECK(ext.extend(M / 2) == M + M / 2);
    CHECK(ext.extend(M - 1) == 2 * M - 1);
    CHECK(ext.extend(3) == 2 * M + 3);
    CHECK(ext.wraps() == 2);
    // Bits above 24 are ignored.
    CHECK(ext.extend(static_cast<std::uint32_t>(M + 10)) == 2 * M + 10);

    ext.reset();  // RS resets the sensor timer
    CHECK(ext.wraps() == 0);
    CHECK(ext.extend(5) == 5);
    CHECK(ext.extend(30) == 30);
}

TEST_CASE("TimestampExtender counts a wrap on every large step back", "[scip][encoding]") {
    constexpr std::uint64_t M = kTimestampModulus;
    TimestampExtender ext;
    std::uint64_t expected = 0;
    std::uint32_t stamp = 0;
    // Scans 25 ms apart for three full wraps.
    for (std::uint64_t t = 0; t < 3 * M + 200000; t += 25 * 4093) {
        stamp = static_cast<std::uint32_t>(t % M);
        expected = t;
        REQUIRE(ext.extend(stamp) == expected);
    }
    CHECK(ext.wraps() == 3);
}
