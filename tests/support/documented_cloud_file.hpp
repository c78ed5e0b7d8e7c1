// What docs/r2dctl.md ("Files") promises about the PLY and PCD files of r2dctl record (written by
// client/cloud_files.cpp's write_cloud_file), checked on a file decoded by the independent reader
// (cloud_file_reader.hpp): the header entries, the fields with their order and types, and every
// value against the points that were written. The expectations are spelled out here from the
// document, not taken from the writer. Each check returns "" or the first mismatch, so that a
// test can say CHECK(check(...) == "").
#pragma once

#include "support/cloud_file_reader.hpp"

#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

namespace r2d::test {

struct DocumentedFileField {
    std::string_view name;
    std::string_view ply_type;  ///< the PLY property type r2dctl writes
    std::string_view pcd_type;  ///< PCD TYPE and SIZE, as the reader's Column::type_name
};

/// docs/r2dctl.md, "Files": the fields in their (canonical) order and their file types.
inline constexpr std::array<DocumentedFileField, 7> documented_file_fields = {{
    {"x", "float", "F4"},
    {"y", "float", "F4"},
    {"z", "float", "F4"},
    {"intensity", "float", "F4"},
    {"t", "float", "F4"},
    {"scan", "uint", "U4"},
    {"beam", "ushort", "U2"},
}};

/// The documented names of a selection, in file order (`wanted` in any order, names from the table).
inline std::vector<std::string> documented_order(const std::vector<std::string>& wanted) {
    std::vector<std::string> out;
    for (const DocumentedFileField& f : documented_file_fields)
        for (const std::string& w : wanted)
            if (w == f.name) out.emplace_back(f.name);
    return out;
}

/// The header of a file holding `points` points with the fields `names` (documented order):
/// PLY "format binary_little_endian 1.0" (or ascii), one element "vertex" whose properties are
/// the fields with their PLY types, a comment naming the frame r2d_pan; PCD VERSION 0.7, the
/// fields with their TYPE and SIZE, COUNT 1, WIDTH points, HEIGHT 1, VIEWPOINT 0 0 0 1 0 0 0,
/// POINTS points, DATA binary (or ascii).
inline std::string check_documented_header(const cloud_file::CloudFile& f, bool binary, const std::vector<std::string>& names,
                                           std::uint64_t points) {
    namespace cf = cloud_file;
    std::ostringstream bad;
    const cf::Encoding encoding = binary ? cf::Encoding::binary_little_endian : cf::Encoding::ascii;
    if (f.encoding != encoding) bad << "encoding " << static_cast<int>(f.encoding) << " instead of " << static_cast<int>(encoding) << "; ";
    if (f.elements.size() != 1) return bad.str() + std::to_string(f.elements.size()) + " elements instead of 1";
    const cf::Element& e = f.elements.front();
    if (e.count != points) bad << e.count << " points instead of " << points << "; ";
    if (e.column_names() != names) {
        bad << "fields";
        for (const auto& n : e.column_names()) bad << ' ' << n;
        bad << " instead of";
        for (const auto& n : names) bad << ' ' << n;
        bad << "; ";
    }
    for (const cf::Column& c : e.columns) {
        const DocumentedFileField* doc = nullptr;
        for (const DocumentedFileField& d : documented_file_fields)
            if (d.name == c.name) doc = &d;
        if (!doc) continue;  // reported above
        const std::string_view want = f.format == cf::Format::ply ? doc->ply_type : doc->pcd_type;
        if (c.type_name != want) bad << "field " << c.name << " has type " << c.type_name << " instead of " << want << "; ";
        if (c.count != 1 || c.is_list()) bad << "field " << c.name << " is not one value a point; ";
    }
    if (f.format == cf::Format::ply) {
        if (e.name != "vertex") bad << "element " << e.name << " instead of vertex; ";
        if (f.format_version != "1.0") bad << "format version " << f.format_version << "; ";
        bool frame_named = false;
        for (const std::string& c : f.comments) frame_named = frame_named || c.find("frame r2d_pan") != std::string::npos;
        if (!frame_named) bad << "no comment names the frame r2d_pan; ";
    } else {
        if (!f.pcd) return bad.str() + "no PCD header";
        if (f.pcd->version != "0.7") bad << "VERSION " << f.pcd->version << "; ";
        if (f.pcd->width != points || f.pcd->height != 1) bad << "WIDTH " << f.pcd->width << " HEIGHT " << f.pcd->height << "; ";
        if (f.pcd->viewpoint != std::array<double, 7>{0, 0, 0, 1, 0, 0, 0}) bad << "VIEWPOINT is not 0 0 0 1 0 0 0; ";
    }
    return bad.str();
}

namespace detail {
/// A float32 field's value equals `want` bit for bit (so -0 differs from 0).
inline bool same_float(const cloud_file::Value& v, float want) {
    const double* d = std::get_if<double>(&v);
    if (!d) return false;
    const auto f = static_cast<float>(*d);
    return static_cast<double>(f) == *d && std::bit_cast<std::uint32_t>(f) == std::bit_cast<std::uint32_t>(want);
}
inline bool same_unsigned(const cloud_file::Value& v, std::uint64_t want) {
    const std::uint64_t* u = std::get_if<std::uint64_t>(&v);
    return u && *u == want;
}
inline std::string show(const cloud_file::Value& v) {
    std::ostringstream s;
    s.precision(17);
    std::visit([&](auto x) { s << x; }, v);
    return s.str();
}
}  // namespace detail

/// Compares rows [first_row, first_row + points.size()) of `e` with `points` (P has x_m, y_m,
/// z_m, intensity, t_s, scan, beam: r2d::client::Point and the daemon's CloudPoint), field by
/// field for every field the file holds. Floats must match bit for bit.
template <class P>
std::string compare_points(const cloud_file::Element& e, std::size_t first_row, std::span<const P> points) {
    if (first_row + points.size() > e.count)
        return "rows " + std::to_string(first_row) + ".." + std::to_string(first_row + points.size()) + " beyond the file's " +
               std::to_string(e.count);
    for (const cloud_file::Column& c : e.columns) {
        std::size_t field = documented_file_fields.size();
        for (std::size_t k = 0; k < documented_file_fields.size(); ++k)
            if (documented_file_fields[k].name == c.name) field = k;
        if (field == documented_file_fields.size()) return "an undocumented field " + c.name;
        for (std::size_t i = 0; i < points.size(); ++i) {
            const P& p = points[i];
            const cloud_file::Value& v = c.at(first_row + i);
            const float floats[5] = {p.x_m, p.y_m, p.z_m, p.intensity, p.t_s};
            const bool same = field < 5 ? detail::same_float(v, floats[field])
                                        : detail::same_unsigned(v, field == 5 ? std::uint64_t{p.scan} : std::uint64_t{p.beam});
            if (!same) {
                std::ostringstream s;
                s.precision(9);
                s << "row " << first_row + i << " field " << c.name << ": the file holds " << detail::show(v) << ", written was ";
                if (field < 5) s << floats[field];
                else s << (field == 5 ? std::uint64_t{p.scan} : std::uint64_t{p.beam});
                return s.str();
            }
        }
    }
    return "";
}

}  // namespace r2d::test
