// The independent PLY / PCD v0.7 reader (support/cloud_file_reader.hpp) is tested before it
// judges r2dctl's files: the specifications' own examples (the PLY cubes with comments, colours,
// edges and a face list; the PCD spec's example header) are read with every value checked, the
// same data in binary of either byte order decodes identically, and a table of broken files is
// refused each with its line (or byte) and its specific reason.
#include "support/cloud_file_reader.hpp"

#include <catch2/catch.hpp>

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

namespace cf = r2d::test::cloud_file;
using cf::ScalarKind;
using cf::ScalarType;

namespace {

cf::CloudFile expect_read(cf::ReadResult r) {
    if (const auto* e = std::get_if<cf::ReadError>(&r)) FAIL("refused: " << e->message());
    return std::get<cf::CloudFile>(std::move(r));
}

/// Binary bodies built value by value in either byte order (the test's own encoder).
struct Bytes {
    bool big_endian = false;
    std::string data;
    template <class T>
    Bytes& put(T value) {
        using U = std::conditional_t<sizeof(T) == 1, std::uint8_t,
                                     std::conditional_t<sizeof(T) == 2, std::uint16_t, std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>>;
        const auto u = std::bit_cast<U>(value);
        for (std::size_t i = 0; i < sizeof(T); ++i) {
            const std::size_t shift = 8 * (big_endian ? sizeof(T) - 1 - i : i);
            data.push_back(static_cast<char>((static_cast<std::uint64_t>(u) >> shift) & 0xFFU));
        }
        return *this;
    }
};

// Paul Bourke's PLY description, its first example (annotations removed): a cube with comments
// and a face list.
constexpr std::string_view spec_cube = R"(ply
format ascii 1.0
comment made by Greg Turk
comment this file is a cube
element vertex 8
property float x
property float y
property float z
element face 6
property list uchar int vertex_index
end_header
0 0 0
0 0 1
0 1 1
0 1 0
1 0 0
1 0 1
1 1 1
1 1 0
4 0 1 2 3
4 7 6 5 4
4 0 4 5 1
4 1 5 6 2
4 2 6 7 3
4 3 7 4 0
)";

constexpr float cube_vertices[8][3] = {{0, 0, 0}, {0, 0, 1}, {0, 1, 1}, {0, 1, 0}, {1, 0, 0}, {1, 0, 1}, {1, 1, 1}, {1, 1, 0}};
const std::vector<std::vector<std::int64_t>> cube_faces = {{0, 1, 2, 3}, {7, 6, 5, 4}, {0, 4, 5, 1},
                                                           {1, 5, 6, 2}, {2, 6, 7, 3}, {3, 7, 4, 0}};

void check_cube(const cf::CloudFile& f) {
    REQUIRE(f.elements.size() == 2);
    const cf::Element& v = f.element("vertex");
    CHECK(v.count == 8);
    CHECK(v.column_names() == std::vector<std::string>{"x", "y", "z"});
    for (const cf::Column& c : v.columns) CHECK(c.type == ScalarType{ScalarKind::floating, 4});
    for (std::size_t i = 0; i < 8; ++i)
        for (std::size_t k = 0; k < 3; ++k) CHECK(v.columns[k].real(i) == cube_vertices[i][k]);
    const cf::Element& face = f.element("face");
    CHECK(face.count == 6);
    const cf::Column& index = face.column("vertex_index");
    REQUIRE(index.is_list());
    CHECK(*index.list_count_type == ScalarType{ScalarKind::unsigned_integer, 1});
    CHECK(index.type == ScalarType{ScalarKind::signed_integer, 4});
    for (std::size_t i = 0; i < 6; ++i) {
        REQUIRE(index.values_in_row(i) == cube_faces[i].size());
        for (std::size_t k = 0; k < cube_faces[i].size(); ++k) CHECK(index.signed_integer(i, k) == cube_faces[i][k]);
    }
}

std::string cube_binary(bool big_endian, std::string_view type_float = "float") {
    std::string text = "ply\nformat " + std::string(big_endian ? "binary_big_endian" : "binary_little_endian") +
                       " 1.0\ncomment made by Greg Turk\nelement vertex 8\nproperty " + std::string(type_float) + " x\nproperty " +
                       std::string(type_float) + " y\nproperty " + std::string(type_float) +
                       " z\nelement face 6\nproperty list uchar int vertex_index\nend_header\n";
    Bytes b{big_endian, {}};
    for (const auto& v : cube_vertices)
        for (float c : v) b.put(c);
    for (const auto& face : cube_faces) {
        b.put(static_cast<std::uint8_t>(face.size()));
        for (std::int64_t i : face) b.put(static_cast<std::int32_t>(i));
    }
    return text + b.data;
}

}  // namespace

TEST_CASE("the PLY spec's cube (comments, a face list) is read with every value", "[cloud_file][ply]") {
    const cf::CloudFile f = expect_read(cf::read_ply(spec_cube));
    CHECK(f.format == cf::Format::ply);
    CHECK(f.encoding == cf::Encoding::ascii);
    CHECK(f.format_version == "1.0");
    CHECK(f.comments == std::vector<std::string>{"made by Greg Turk", "this file is a cube"});
    check_cube(f);
    CHECK(f.header_bytes == spec_cube.find("end_header\n") + 11);
    // read_cloud_file tells PLY from PCD by the magic.
    check_cube(expect_read(cf::read_cloud_file(spec_cube)));
}

TEST_CASE("the same cube in binary, little- and big-endian, decodes to the same values", "[cloud_file][ply]") {
    check_cube(expect_read(cf::read_ply(cube_binary(false))));
    check_cube(expect_read(cf::read_ply(cube_binary(true))));
    check_cube(expect_read(cf::read_ply(cube_binary(true, "float32"))));  // the sized alias
}

TEST_CASE("the PLY spec's second cube: colours, edges, obj_info, several elements", "[cloud_file][ply]") {
    const std::string text = R"(ply
format ascii 1.0
comment author: Greg Turk
comment object: another cube
obj_info num_cols 3
element vertex 8
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
element face 7
property list uchar int vertex_index
element edge 5
comment edges follow
property int vertex1
property int vertex2
property uchar red
property uchar green
property uchar blue
end_header
0 0 0 255 0 0
0 0 1 255 0 0
0 1 1 255 0 0
0 1 0 255 0 0
1 0 0 0 0 255
1 0 1 0 0 255
1 1 1 0 0 255
1 1 0 0 0 255
3 0 1 2
3 0 2 3
4 7 6 5 4
4 0 4 5 1
4 1 5 6 2
4 2 6 7 3
4 3 7 4 0
0 1 255 255 255
1 2 255 255 255
2 3 255 255 255
3 0 255 255 255
2 0 0 0 0
)";
    const cf::CloudFile f = expect_read(cf::read_ply(text));
    CHECK(f.comments == std::vector<std::string>{"author: Greg Turk", "object: another cube", "edges follow"});
    CHECK(f.obj_info == std::vector<std::string>{"num_cols 3"});
    REQUIRE(f.elements.size() == 3);
    const cf::Element& v = f.element("vertex");
    CHECK(v.column_names() == std::vector<std::string>{"x", "y", "z", "red", "green", "blue"});
    CHECK(v.column("red").type == ScalarType{ScalarKind::unsigned_integer, 1});
    CHECK(v.column("red").unsigned_integer(3) == 255);
    CHECK(v.column("blue").unsigned_integer(4) == 255);
    CHECK(v.column("z").real(2) == 1.0);
    const cf::Column& index = f.element("face").column("vertex_index");
    CHECK(index.values_in_row(0) == 3);
    CHECK(index.values_in_row(2) == 4);
    CHECK(index.signed_integer(6, 3) == 0);
    const cf::Element& e = f.element("edge");
    CHECK(e.count == 5);
    CHECK(e.column("vertex1").type == ScalarType{ScalarKind::signed_integer, 4});
    CHECK(e.column("vertex1").signed_integer(4) == 2);
    CHECK(e.column("green").unsigned_integer(4) == 0);
    CHECK(e.row(0) == std::vector<cf::Value>{std::int64_t{0}, std::int64_t{1}, std::uint64_t{255}, std::uint64_t{255}, std::uint64_t{255}});
}

TEST_CASE("every PLY type and alias, at its limits, in ASCII and in both byte orders", "[cloud_file][ply]") {
    const std::string header_tail =
        " 1.0\nelement v 2\nproperty char a\nproperty int8 b\nproperty uchar c\nproperty uint8 d\nproperty short e\n"
        "property int16 f\nproperty ushort g\nproperty uint16 h\nproperty int i\nproperty int32 j\nproperty uint k\n"
        "property uint32 l\nproperty float m\nproperty float32 n\nproperty double o\nproperty float64 p\n"
        "property list ushort short q\nend_header\n";
    const double tiny = std::numeric_limits<double>::denorm_min();
    const float tiny_f = std::numeric_limits<float>::denorm_min();
    const auto fill = [&](Bytes& b) {
        b.put(std::int8_t{-128}).put(std::int8_t{127}).put(std::uint8_t{0}).put(std::uint8_t{255});
        b.put(std::int16_t{-32768}).put(std::int16_t{32767}).put(std::uint16_t{0}).put(std::uint16_t{65535});
        b.put(std::numeric_limits<std::int32_t>::min()).put(std::numeric_limits<std::int32_t>::max());
        b.put(std::uint32_t{0}).put(std::numeric_limits<std::uint32_t>::max());
        b.put(-0.0F).put(tiny_f).put(-1e308).put(tiny);
        b.put(std::uint16_t{2}).put(std::int16_t{-1}).put(std::int16_t{1});
        // The second row: small values.
        b.put(std::int8_t{-1}).put(std::int8_t{1}).put(std::uint8_t{2}).put(std::uint8_t{3});
        b.put(std::int16_t{-4}).put(std::int16_t{5}).put(std::uint16_t{6}).put(std::uint16_t{7});
        b.put(std::int32_t{-8}).put(std::int32_t{9}).put(std::uint32_t{10}).put(std::uint32_t{11});
        b.put(0.1F).put(-2.5F).put(0.1).put(3.0);
        b.put(std::uint16_t{0});
    };
    const std::string ascii_body =
        "-128 127 0 255 -32768 32767 0 65535 -2147483648 2147483647 0 4294967295 -0 1.40129846e-45 -1e308 4.9406564584124654e-324 2 -1 1\n"
        "-1 1 2 3 -4 5 6 7 -8 9 10 11 0.1 -2.5 0.1 3 0\n";
    for (const int variant : {0, 1, 2}) {
        std::string text;
        if (variant == 0) {
            text = "ply\nformat ascii" + header_tail + ascii_body;
        } else {
            Bytes b{variant == 2, {}};
            fill(b);
            text = "ply\nformat " + std::string(variant == 2 ? "binary_big_endian" : "binary_little_endian") + header_tail + b.data;
        }
        INFO("variant " << variant);
        const cf::CloudFile f = expect_read(cf::read_ply(text));
        const cf::Element& v = f.element("v");
        CHECK(v.column("a").signed_integer(0) == -128);
        CHECK(v.column("b").signed_integer(0) == 127);
        CHECK(v.column("d").unsigned_integer(0) == 255);
        CHECK(v.column("e").signed_integer(0) == -32768);
        CHECK(v.column("h").unsigned_integer(0) == 65535);
        CHECK(v.column("i").signed_integer(0) == std::numeric_limits<std::int32_t>::min());
        CHECK(v.column("l").unsigned_integer(0) == std::numeric_limits<std::uint32_t>::max());
        CHECK(v.column("l").type_name == "uint32");
        CHECK(std::signbit(v.column("m").real(0)));
        CHECK(v.column("n").real(0) == static_cast<double>(tiny_f));
        CHECK(v.column("o").real(0) == -1e308);
        CHECK(v.column("p").real(0) == tiny);
        CHECK(v.column("p").type == ScalarType{ScalarKind::floating, 8});
        CHECK(v.column("q").values_in_row(0) == 2);
        CHECK(v.column("q").signed_integer(0, 0) == -1);
        CHECK(v.column("q").values_in_row(1) == 0);
        CHECK(v.column("a").signed_integer(1) == -1);
        CHECK(v.column("k").unsigned_integer(1) == 10);
        CHECK(v.column("m").real(1) == static_cast<double>(0.1F));  // a float32 read as float32, not as 0.1
        CHECK(v.column("o").real(1) == 0.1);
    }
}

TEST_CASE("the PCD spec's example header, and PCD with COUNT > 1, padding fields and every type", "[cloud_file][pcd]") {
    SECTION("the spec's example (VERSION .7, x y z rgb), ASCII") {
        // The header exactly as in PCL's "The PCD (Point Cloud Data) file format"; its first
        // three points, then generated ones up to the 213 it declares.
        std::string text =
            "# .PCD v.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            "WIDTH 213\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 213\nDATA ascii\n"
            "0.93773 0.33763 0 4.2108e+06\n0.90805 0.35641 0 4.2108e+06\n0.81915 0.32 0 4.2108e+06\n";
        for (int i = 3; i < 213; ++i) text += std::to_string(i) + " -" + std::to_string(i) + ".5 0 4.808e+06\n";
        const cf::CloudFile f = expect_read(cf::read_cloud_file(text));
        CHECK(f.format == cf::Format::pcd);
        CHECK(f.encoding == cf::Encoding::ascii);
        REQUIRE(f.pcd);
        CHECK(f.pcd->version == ".7");
        CHECK(f.pcd->width == 213);
        CHECK(f.pcd->height == 1);
        CHECK(f.pcd->points == 213);
        CHECK(f.pcd->viewpoint == std::array<double, 7>{0, 0, 0, 1, 0, 0, 0});
        CHECK(f.comments == std::vector<std::string>{" .PCD v.7 - Point Cloud Data file format"});
        const cf::Element& p = f.element("points");
        CHECK(p.count == 213);
        CHECK(p.column_names() == std::vector<std::string>{"x", "y", "z", "rgb"});
        CHECK(p.column("rgb").type_name == "F4");
        CHECK(p.column("x").real(0) == static_cast<double>(0.93773F));
        CHECK(p.column("y").real(2) == static_cast<double>(0.32F));
        CHECK(p.column("rgb").real(1) == static_cast<double>(4.2108e+06F));
        CHECK(p.column("y").real(212) == -212.5);
    }
    SECTION("binary: every TYPE and SIZE, COUNT 3, '_' padding twice, an organised 2 x 2 cloud") {
        const std::string header =
            "# comment before VERSION\nVERSION 0.7\nFIELDS a b c d e f g h _ _ n\n# a comment between entries\n"
            "SIZE 1 2 4 8 1 2 4 8 1 1 4\nTYPE I I I I U U U U U U F\nCOUNT 1 1 1 1 1 1 1 1 1 1 3\nWIDTH 2\nHEIGHT 2\n"
            "VIEWPOINT 1.5 -2 3 0.7071 0 0.7071 0\nPOINTS 4\nDATA binary\n";
        Bytes b;
        for (int i = 0; i < 4; ++i) {
            b.put(static_cast<std::int8_t>(-i)).put(static_cast<std::int16_t>(-300 * i)).put(static_cast<std::int32_t>(-70000 * i));
            b.put(std::numeric_limits<std::int64_t>::min() + i);
            b.put(static_cast<std::uint8_t>(200 + i)).put(static_cast<std::uint16_t>(60000 + i)).put(static_cast<std::uint32_t>(4'000'000'000U + i));
            b.put(std::numeric_limits<std::uint64_t>::max() - static_cast<std::uint64_t>(i));
            b.put(std::uint8_t{0xAA}).put(std::uint8_t{0xBB});
            for (int k = 0; k < 3; ++k) b.put(0.25F * static_cast<float>(i * 3 + k));
        }
        const cf::CloudFile f = expect_read(cf::read_pcd(header + b.data));
        CHECK(f.encoding == cf::Encoding::binary_little_endian);
        CHECK(f.pcd->viewpoint[0] == 1.5);
        CHECK(f.pcd->viewpoint[3] == 0.7071);
        CHECK(f.comments.size() == 2);
        const cf::Element& p = f.element("points");
        REQUIRE(p.count == 4);
        CHECK(p.columns[8].name == "_");
        CHECK(p.columns[9].unsigned_integer(3) == 0xBB);
        for (std::size_t i = 0; i < 4; ++i) {
            const auto ii = static_cast<std::int64_t>(i);
            CHECK(p.column("a").signed_integer(i) == -ii);
            CHECK(p.column("b").signed_integer(i) == -300 * ii);
            CHECK(p.column("c").signed_integer(i) == -70000 * ii);
            CHECK(p.column("d").signed_integer(i) == std::numeric_limits<std::int64_t>::min() + ii);
            CHECK(p.column("e").unsigned_integer(i) == 200 + i);
            CHECK(p.column("f").unsigned_integer(i) == 60000 + i);
            CHECK(p.column("g").unsigned_integer(i) == 4'000'000'000U + i);
            CHECK(p.column("h").unsigned_integer(i) == std::numeric_limits<std::uint64_t>::max() - i);
            REQUIRE(p.column("n").values_in_row(i) == 3);
            for (std::size_t k = 0; k < 3; ++k) CHECK(p.column("n").real(i, k) == 0.25 * static_cast<double>(i * 3 + k));
        }
        CHECK(p.row(1).size() == 13);
    }
    SECTION("ASCII with integers at their limits and COUNT 2; an empty cloud in both encodings") {
        const std::string text =
            "VERSION 0.7\nFIELDS i u d\nSIZE 8 8 8\nTYPE I U F\nCOUNT 1 1 2\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\n"
            "DATA ascii\n-9223372036854775808\t18446744073709551615   1e-300 -7\n";
        const cf::CloudFile f = expect_read(cf::read_pcd(text));
        const cf::Element& p = f.element("points");
        CHECK(p.column("i").signed_integer(0) == std::numeric_limits<std::int64_t>::min());
        CHECK(p.column("u").unsigned_integer(0) == std::numeric_limits<std::uint64_t>::max());
        CHECK(p.column("d").real(0, 0) == 1e-300);
        CHECK(p.column("d").real(0, 1) == -7.0);
        for (const char* data : {"ascii", "binary"}) {
            const std::string empty = std::string("VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nCOUNT 1\nWIDTH 0\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
                                                  "POINTS 0\nDATA ") + data + "\n";
            CHECK(expect_read(cf::read_pcd(empty)).element("points").count == 0);
        }
    }
}

TEST_CASE("an ASCII body's last line may lack its newline, a file is read from disk", "[cloud_file]") {
    const std::string ply = "ply\nformat ascii 1.0\nelement v 2\nproperty uchar a\nend_header\n1\n2";
    CHECK(expect_read(cf::read_ply(ply)).element("v").column("a").unsigned_integer(1) == 2);
    const auto missing = cf::read_cloud_file_at("/nonexistent/cloud.ply");
    REQUIRE(std::holds_alternative<cf::ReadError>(missing));
    CHECK(std::get<cf::ReadError>(missing).message().find("cannot open /nonexistent/cloud.ply") != std::string::npos);
}

namespace {

struct Broken {
    const char* what;
    std::string text;
    std::size_t line;  ///< 0: the place is a byte offset
    std::uint64_t byte_offset;
    const char* reason;  ///< a substring of the expected reason
};

const std::string ply_v3 = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty uchar c\nproperty list uchar short l\nend_header\n";
const std::string ply_b3 = "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty uchar c\nend_header\n";
const std::string ply_bl = "ply\nformat binary_little_endian 1.0\nelement f 1\nproperty list char int l\nend_header\n";

std::string pcd_header(const std::string& fields, const std::string& size, const std::string& type, const std::string& count,
                       const std::string& whp = "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n", const std::string& data = "DATA ascii\n") {
    return "VERSION 0.7\nFIELDS " + fields + "\nSIZE " + size + "\nTYPE " + type + "\nCOUNT " + count + "\n" + whp + data;
}
/// Each case must be refused at its line (or byte) with its reason.
void check_refused(const std::vector<Broken>& cases, cf::ReadResult (*read)(std::string_view)) {
    for (const Broken& c : cases) {
        INFO(c.what);
        const auto r = read(c.text);
        REQUIRE(std::holds_alternative<cf::ReadError>(r));
        const cf::ReadError& e = std::get<cf::ReadError>(r);
        INFO(e.message());
        CHECK(e.line == c.line);
        if (c.line == 0) CHECK(e.byte_offset == c.byte_offset);
        CHECK(e.reason.find(c.reason) != std::string::npos);
    }
}

const std::string pcd_ok = pcd_header("x c", "4 1", "F U", "1 1");
const std::string pcd_bin = pcd_header("x c", "4 1", "F U", "1 1", "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n", "DATA binary\n");

}  // namespace

TEST_CASE("broken PLY files are refused, each with its line and its reason", "[cloud_file][ply][errors]") {
    const std::size_t b3 = ply_b3.size();
    const std::size_t bl = ply_bl.size();
    const std::vector<Broken> cases = {
        {"empty file", "", 1, 0, "missing magic line 'ply'"},
        {"wrong magic", "PLY\nformat ascii 1.0\nend_header\n", 1, 0, "missing magic line 'ply'"},
        {"magic with more", "ply x\nformat ascii 1.0\nend_header\n", 1, 0, "missing magic line 'ply'"},
        {"CRLF magic", "ply\r\nformat ascii 1.0\r\nend_header\r\n", 1, 0, "carriage return"},
        {"CRLF format", "ply\nformat ascii 1.0\r\nend_header\n", 2, 0, "carriage return"},
        {"no format line", "ply\ncomment first\nformat ascii 1.0\nend_header\n", 2, 0, "the second line must be the format line"},
        {"unknown format", "ply\nformat binary_middle_endian 1.0\nend_header\n", 2, 0, "unknown format 'binary_middle_endian'"},
        {"unknown version", "ply\nformat ascii 2.0\nend_header\n", 2, 0, "unknown format version '2.0'"},
        {"format without version", "ply\nformat ascii\nend_header\n", 2, 0, "'format <encoding> <version>'"},
        {"second format", "ply\nformat ascii 1.0\nformat ascii 1.0\nend_header\n", 3, 0, "a second format line"},
        {"property before element", "ply\nformat ascii 1.0\nproperty float x\nelement v 0\nend_header\n", 3, 0, "a property before any element"},
        {"duplicate property", "ply\nformat ascii 1.0\nelement v 0\nproperty float x\nproperty int x\nend_header\n", 5, 0,
         "duplicate property name 'x' in element v"},
        {"duplicate element", "ply\nformat ascii 1.0\nelement v 0\nelement v 0\nend_header\n", 4, 0, "duplicate element name 'v'"},
        {"negative count", "ply\nformat ascii 1.0\nelement v -1\nend_header\n", 3, 0, "bad count '-1' for element v"},
        {"count with junk", "ply\nformat ascii 1.0\nelement v 3x\nend_header\n", 3, 0, "bad count '3x'"},
        {"count too large", "ply\nformat ascii 1.0\nelement v 99999999999999999999\nend_header\n", 3, 0, "bad count"},
        {"element without count", "ply\nformat ascii 1.0\nelement v\nend_header\n", 3, 0, "'element <name> <count>'"},
        {"unknown type", "ply\nformat ascii 1.0\nelement v 0\nproperty float16 x\nend_header\n", 4, 0, "unknown property type 'float16'"},
        {"property without name", "ply\nformat ascii 1.0\nelement v 0\nproperty float\nend_header\n", 4, 0, "'property <type> <name>'"},
        {"list with a float count", "ply\nformat ascii 1.0\nelement f 0\nproperty list float int l\nend_header\n", 4, 0,
         "a list's count type must be an integer type"},
        {"list without name", "ply\nformat ascii 1.0\nelement f 0\nproperty list uchar int\nend_header\n", 4, 0,
         "'property list <count type> <item type> <name>'"},
        {"list of an unknown type", "ply\nformat ascii 1.0\nelement f 0\nproperty list uchar integer l\nend_header\n", 4, 0,
         "unknown property type 'integer'"},
        {"unknown keyword", "ply\nformat ascii 1.0\nelemnt v 0\nend_header\n", 3, 0, "unknown header keyword 'elemnt'"},
        {"empty header line", "ply\nformat ascii 1.0\n\nend_header\n", 3, 0, "an empty line in the header"},
        {"CR in the header", "ply\nformat ascii 1.0\ncomment x\r\nend_header\n", 3, 0, "carriage return"},
        {"no end_header", "ply\nformat ascii 1.0\nelement v 0\n", 4, 0, "no end_header"},
        {"end_header without newline", "ply\nformat ascii 1.0\nelement v 0\nend_header", 4, 0, "end_header must be followed by a newline"},
        {"end_header with more", "ply\nformat ascii 1.0\nend_header x\n", 3, 0, "must hold nothing else"},
        {"end_header CRLF", "ply\nformat ascii 1.0\nend_header\r\n", 3, 0, "carriage return"},
        {"ASCII: too few rows", ply_v3 + "1 2 0\n", 9, 0, "the file ends before row 1 of element vertex (2 declared)"},
        {"ASCII: too many values", ply_v3 + "1 2 0 7\n1 2 0\n", 8, 0, "wrong number of values for row 0 of element vertex"},
        {"ASCII: too few values", ply_v3 + "1 2\n1 2 0\n", 8, 0, "wrong number of values for row 0"},
        {"ASCII: a list longer than the line", ply_v3 + "1 2 0\n1 2 3 5 6\n", 9, 0, "wrong number of values for row 1"},
        {"ASCII: an empty line", ply_v3 + "\n1 2 0\n", 8, 0, "wrong number of values"},
        {"ASCII: unparsable float", ply_v3 + "1.5.2 2 0\n1 2 0\n", 8, 0, "unparsable value '1.5.2' for property x (float32)"},
        {"ASCII: float out of range", ply_v3 + "1e39 2 0\n1 2 0\n", 8, 0, "unparsable value '1e39' for property x"},
        {"ASCII: uchar out of range", ply_v3 + "1 256 0\n1 2 0\n", 8, 0, "unparsable value '256' for property c (uint8)"},
        {"ASCII: negative uchar", ply_v3 + "1 -1 0\n1 2 0\n", 8, 0, "unparsable value '-1' for property c"},
        {"ASCII: short out of range", ply_v3 + "1 2 1 40000\n1 2 0\n", 8, 0, "unparsable value '40000' for property l (int16)"},
        {"ASCII: a float where an integer goes", ply_v3 + "1 2.0 0\n1 2 0\n", 8, 0, "unparsable value '2.0' for property c"},
        {"ASCII: bad list length", ply_v3 + "1 2 x\n1 2 0\n", 8, 0, "unparsable list length 'x'"},
        {"ASCII: trailing data", ply_v3 + "1 2 0\n1 2 0\n1 2 0\n", 10, 0, "trailing data after the last element"},
        {"ASCII: a trailing empty line", ply_v3 + "1 2 0\n1 2 0\n\n", 10, 0, "trailing data after the last element"},
        {"binary: too few bytes", ply_b3 + std::string(9, '\0'), 0, b3, "too few bytes: element vertex declares 2 rows of 5 bytes, 9 bytes left"},
        {"binary: trailing bytes", ply_b3 + std::string(11, '\0'), 0, b3 + 10, "1 trailing bytes after the last element"},
        {"binary: a list past the end", ply_bl + std::string("\x02\0\0\0\0", 5), 0, bl + 1, "too few bytes: a list of 2 in row 0 of element f"},
        {"binary: a negative list length", ply_bl + std::string("\xff", 1), 0, bl + 1, "negative list length -1"},
        {"binary: ends before a list length", ply_bl, 0, bl, "too few bytes: the file ends inside row 0 of element f (property l)"},
    };
    check_refused(cases, cf::read_ply);
}

TEST_CASE("broken PCD files are refused, each with its line and its reason", "[cloud_file][pcd][errors]") {
    const std::string whp = "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n";
    const std::vector<Broken> cases = {
        {"empty file", "", 1, 0, "the header ends before VERSION"},
        {"no VERSION", "FIELDS x\nSIZE 4\n", 1, 0, "VERSION expected, found FIELDS"},
        {"VERSION 0.6", "VERSION 0.6\nFIELDS x\n", 1, 0, "unsupported VERSION"},
        {"VERSION twice", "VERSION 0.7 0.7\n", 1, 0, "unsupported VERSION"},
        {"entries out of order", "VERSION 0.7\nSIZE 4\nFIELDS x\n", 2, 0, "FIELDS expected, found SIZE"},
        {"no COUNT (the order is mandatory)", "VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\n" + whp + "DATA ascii\n1\n2\n", 5, 0,
         "COUNT expected, found WIDTH"},
        {"unknown entry", "VERSION 0.7\nFIELDS x\nCOLOR red\n", 3, 0, "unknown header entry 'COLOR'"},
        {"lower-case entry", "version 0.7\n", 1, 0, "unknown header entry 'version'"},
        {"no fields", "VERSION 0.7\nFIELDS\n", 2, 0, "FIELDS names no field"},
        {"duplicate field", "VERSION 0.7\nFIELDS x y x\n", 2, 0, "duplicate field name 'x'"},
        {"SIZE count", pcd_header("x c", "4", "F U", "1 1"), 3, 0, "SIZE has 1 entries for 2 fields"},
        {"SIZE 3", pcd_header("x c", "4 3", "F U", "1 1"), 3, 0, "SIZE of field c must be 1, 2, 4 or 8, not '3'"},
        {"TYPE count", pcd_header("x c", "4 1", "F U U", "1 1"), 4, 0, "TYPE has 3 entries for 2 fields"},
        {"TYPE X", pcd_header("x c", "4 1", "F X", "1 1"), 4, 0, "TYPE of field c must be I, U or F, not 'X'"},
        {"TYPE F SIZE 2", pcd_header("x c", "2 1", "F U", "1 1"), 4, 0, "field x: TYPE F needs SIZE 4 or 8, not 2"},
        {"TYPE F SIZE 1", pcd_header("x c", "4 1", "F F", "1 1"), 4, 0, "field c: TYPE F needs SIZE 4 or 8, not 1"},
        {"COUNT count", pcd_header("x c", "4 1", "F U", "1"), 5, 0, "COUNT has 1 entries for 2 fields"},
        {"COUNT 0", pcd_header("x c", "4 1", "F U", "1 0"), 5, 0, "COUNT of field c must be a number in [1, 2^32], not '0'"},
        {"WIDTH not a number", pcd_header("x c", "4 1", "F U", "1 1", "WIDTH two\n"), 6, 0, "bad WIDTH 'two'"},
        {"HEIGHT twice", pcd_header("x c", "4 1", "F U", "1 1", "WIDTH 2\nHEIGHT 1 1\n"), 7, 0, "HEIGHT takes one number"},
        {"VIEWPOINT 6 numbers", pcd_header("x c", "4 1", "F U", "1 1", "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0\n"), 8, 0,
         "VIEWPOINT takes 7 numbers"},
        {"VIEWPOINT not a number", pcd_header("x c", "4 1", "F U", "1 1", "WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 one 0 0 0\n"), 8, 0,
         "bad VIEWPOINT number 'one'"},
        {"POINTS != WIDTH * HEIGHT", pcd_header("x c", "4 1", "F U", "1 1", "WIDTH 2\nHEIGHT 2\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\n"), 9, 0,
         "POINTS 2 is not WIDTH * HEIGHT = 2 * 2"},
        {"binary_compressed", pcd_header("x c", "4 1", "F U", "1 1", whp, "DATA binary_compressed\n"), 10, 0,
         "DATA binary_compressed is not supported by this reader"},
        {"unknown DATA", pcd_header("x c", "4 1", "F U", "1 1", whp, "DATA text\n"), 10, 0, "unknown DATA 'text'"},
        {"no DATA", pcd_header("x c", "4 1", "F U", "1 1", whp, ""), 10, 0, "the header ends before DATA"},
        {"DATA without newline", pcd_header("x c", "4 1", "F U", "1 1", whp, "DATA ascii"), 10, 0, "the header ends without a newline"},
        {"CR in the header", "VERSION 0.7\r\n", 1, 0, "carriage return"},
        {"empty header line", "VERSION 0.7\n\nFIELDS x\n", 2, 0, "an empty line in the header"},
        {"ASCII: too few points", pcd_ok + "1.5 2\n", 12, 0, "the file ends before point 1 (2 declared)"},
        {"ASCII: too many values", pcd_ok + "1.5 2 3\n1 2\n", 11, 0, "wrong number of values for point 0: 3, the fields take 2"},
        {"ASCII: too few values", pcd_ok + "1.5\n1 2\n", 11, 0, "wrong number of values for point 0: 1, the fields take 2"},
        {"ASCII: unparsable", pcd_ok + "1.5 2\nx 2\n", 12, 0, "unparsable value 'x' for field x (float32)"},
        {"ASCII: U1 out of range", pcd_ok + "1.5 2\n1 256\n", 12, 0, "unparsable value '256' for field c (uint8)"},
        {"ASCII: trailing data", pcd_ok + "1.5 2\n1 2\n3 4\n", 13, 0, "trailing data after the last point"},
        {"binary: too few bytes", pcd_bin + std::string(9, '\0'), 0, pcd_bin.size() + 9, "too few bytes: 2 points of 5 bytes, the body has 9"},
        {"binary: trailing bytes", pcd_bin + std::string(12, '\0'), 0, pcd_bin.size() + 10, "2 trailing bytes after the last point"},
    };
    check_refused(cases, cf::read_pcd);
}
