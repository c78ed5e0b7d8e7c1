// A strict reader of PLY and PCD v0.7 point-cloud files, written for the tests from the formats'
// specifications (Paul Bourke's PLY description as read by rply, PCL and Open3D; PCL's "The PCD
// (Point Cloud Data) file format", v0.7). It shares nothing with client/cloud_files.* or
// client/protocol.*: it is the independent judge of the files that r2dctl record writes, so any
// header that strays from the specs is refused with the line and the reason, and a body is
// decoded by the layout its header declares, never by the layout r2dctl is known to use.
//
// What is accepted, and what is refused:
//  - PLY: line 1 "ply"; line 2 "format ascii|binary_little_endian|binary_big_endian 1.0";
//    "comment" and "obj_info" lines anywhere after it; "element <name> <count>" followed by its
//    "property <type> <name>" and "property list <count type> <item type> <name>" lines (types
//    char uchar short ushort int uint float double and int8 ... float64; a list's count type is
//    an integer type); "end_header" then exactly one '\n'. ASCII bodies hold one element row per
//    line; binary bodies must end exactly after the last row.
//  - PCD: the entries VERSION (0.7 or .7), FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT,
//    POINTS, DATA, all present and in this order, '#' comment lines between them; one SIZE, TYPE
//    and COUNT per field (TYPE I or U with SIZE 1, 2, 4 or 8; F with 4 or 8; COUNT >= 1);
//    WIDTH * HEIGHT == POINTS; 7 VIEWPOINT numbers; DATA ascii (one point per line) or binary
//    (little-endian, packed, point after point); binary_compressed is recognised and refused.
//    Field names are unique except "_", PCL's padding name.
//  - Header lines end with '\n' only (a '\r' is refused). The last line of an ASCII body may lack
//    its '\n'; nothing may follow it.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace r2d::test::cloud_file {

enum class ScalarKind : std::uint8_t { signed_integer, unsigned_integer, floating };

struct ScalarType {
    ScalarKind kind = ScalarKind::floating;
    std::size_t size_bytes = 4;  ///< 1, 2, 4 or 8
    friend bool operator==(const ScalarType&, const ScalarType&) = default;
};

/// A decoded value: int64 for signed integer types, uint64 for unsigned ones, double for
/// floating types (a float32 is converted exactly).
using Value = std::variant<std::int64_t, std::uint64_t, double>;

/// A PLY property or a PCD field, with its values for every row of its element.
struct Column {
    std::string name;
    /// The type as the header wrote it: "float", "uint8", ... for PLY; "F4", "U2", ... for PCD.
    std::string type_name;
    ScalarType type;                     ///< the values' type (a list's items)
    std::size_t count = 1;               ///< values per row (PCD COUNT); 1 for a PLY scalar
    std::optional<ScalarType> list_count_type;  ///< PLY "property list": the length's type
    std::vector<Value> values;           ///< row after row
    std::vector<std::size_t> list_starts;  ///< lists only: rows + 1 offsets into `values`

    [[nodiscard]] bool is_list() const noexcept { return list_count_type.has_value(); }
    /// Values of `row` (count, or the list's length).
    [[nodiscard]] std::size_t values_in_row(std::size_t row) const;
    /// The k-th value of `row`; std::bad_variant_access when the type does not match, and
    /// std::out_of_range outside the data.
    [[nodiscard]] const Value& at(std::size_t row, std::size_t k = 0) const;
    [[nodiscard]] double real(std::size_t row, std::size_t k = 0) const { return std::get<double>(at(row, k)); }
    [[nodiscard]] std::int64_t signed_integer(std::size_t row, std::size_t k = 0) const { return std::get<std::int64_t>(at(row, k)); }
    [[nodiscard]] std::uint64_t unsigned_integer(std::size_t row, std::size_t k = 0) const {
        return std::get<std::uint64_t>(at(row, k));
    }
};

/// A PLY element, or a PCD file's points (named "points").
struct Element {
    std::string name;
    std::uint64_t count = 0;  ///< rows
    std::vector<Column> columns;

    /// The column named `name`, or nullptr.
    [[nodiscard]] const Column* find(std::string_view column_name) const noexcept;
    /// The column named `name`; std::out_of_range when there is none.
    [[nodiscard]] const Column& column(std::string_view column_name) const;
    /// The names of the columns, in header order.
    [[nodiscard]] std::vector<std::string> column_names() const;
    /// Every value of `row`, column after column (a list's items, a PCD COUNT's values in turn).
    [[nodiscard]] std::vector<Value> row(std::size_t index) const;
};

enum class Format : std::uint8_t { ply, pcd };
enum class Encoding : std::uint8_t { ascii, binary_little_endian, binary_big_endian };

/// The PCD header entries beyond the fields.
struct PcdHeader {
    std::string version;  ///< as written: "0.7" or ".7"
    std::uint64_t width = 0;
    std::uint64_t height = 0;
    std::array<double, 7> viewpoint{};
    std::uint64_t points = 0;
};

struct CloudFile {
    Format format = Format::ply;
    Encoding encoding = Encoding::ascii;
    std::string format_version;         ///< PLY: "1.0"; PCD: PcdHeader::version
    std::vector<std::string> comments;  ///< PLY "comment" texts; PCD '#' lines without the '#'
    std::vector<std::string> obj_info;  ///< PLY only
    std::vector<Element> elements;      ///< PCD: exactly one, "points"
    std::optional<PcdHeader> pcd;
    std::size_t header_bytes = 0;       ///< where the body starts

    [[nodiscard]] const Element* find(std::string_view element_name) const noexcept;
    /// The element named `name`; std::out_of_range when there is none.
    [[nodiscard]] const Element& element(std::string_view element_name) const;
};

struct ReadError {
    std::size_t line = 0;          ///< 1-based line of the file; 0 when the place is a byte offset
    std::uint64_t byte_offset = 0; ///< where, when `line` is 0 (binary bodies, file errors)
    std::string reason;
    /// "line 4: <reason>" or "byte 1234: <reason>".
    [[nodiscard]] std::string message() const;
};

using ReadResult = std::variant<CloudFile, ReadError>;

[[nodiscard]] ReadResult read_ply(std::string_view bytes);
[[nodiscard]] ReadResult read_pcd(std::string_view bytes);
/// PLY when the bytes start with "ply", PCD otherwise.
[[nodiscard]] ReadResult read_cloud_file(std::string_view bytes);
/// Reads the file at `path` (an unreadable file is a ReadError too).
[[nodiscard]] ReadResult read_cloud_file_at(const std::filesystem::path& path);

}  // namespace r2d::test::cloud_file
