#include "r2d/client/cloud_files.hpp"

#include <cstdio>
#include <string>
#include <vector>

namespace r2d::client {

namespace {

std::string_view ply_type(Datatype d) {
    switch (d) {
    case Datatype::uint16: return "ushort";
    case Datatype::uint32: return "uint";
    default: return "float";
    }
}

char pcd_type(Datatype d) { return d == Datatype::float32 ? 'F' : 'U'; }

/// The value of `f` as text: floats with 9 significant digits (they read back exactly).
void append_text(std::string& line, const Point& p, Field f) {
    char buf[32];
    switch (f) {
    case Field::x: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.x_m)); break;
    case Field::y: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.y_m)); break;
    case Field::z: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.z_m)); break;
    case Field::intensity: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.intensity)); break;
    case Field::t: std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(p.t_s)); break;
    case Field::scan: std::snprintf(buf, sizeof buf, "%u", static_cast<unsigned>(p.scan)); break;
    case Field::beam: std::snprintf(buf, sizeof buf, "%u", static_cast<unsigned>(p.beam)); break;
    }
    if (!line.empty()) line += ' ';
    line += buf;
}

}  // namespace

bool write_cloud_file(std::ostream& out, CloudFileFormat format, bool binary, std::span<const Point> points, FieldSet fields) {
    std::vector<FieldInfo> chosen;
    for (const FieldInfo& f : field_table())
        if (fields.contains(f.field)) chosen.push_back(f);
    if (format == CloudFileFormat::ply) {
        out << "ply\nformat " << (binary ? "binary_little_endian" : "ascii") << " 1.0\n"
            << "comment r2dlidard cloud, frame " << cloud_frame_id << ", metres\n"
            << "element vertex " << points.size() << '\n';
        for (const FieldInfo& f : chosen) out << "property " << ply_type(f.datatype) << ' ' << f.name << '\n';
        out << "end_header\n";
    } else {
        out << "# .PCD v0.7 - r2dlidard cloud, frame " << cloud_frame_id << ", metres\nVERSION 0.7\nFIELDS";
        for (const FieldInfo& f : chosen) out << ' ' << f.name;
        out << "\nSIZE";
        for (const FieldInfo& f : chosen) out << ' ' << datatype_size(f.datatype);
        out << "\nTYPE";
        for (const FieldInfo& f : chosen) out << ' ' << pcd_type(f.datatype);
        out << "\nCOUNT";
        for (std::size_t i = 0; i < chosen.size(); ++i) out << " 1";
        out << "\nWIDTH " << points.size() << "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " << points.size() << "\nDATA "
            << (binary ? "binary" : "ascii") << '\n';
    }
    if (binary) {
        // Both formats pack the fields of a point without padding, points one after another.
        std::size_t step = 0;
        for (const FieldInfo& f : chosen) step += datatype_size(f.datatype);
        std::vector<std::byte> buffer(step * std::min<std::size_t>(points.size(), 4096));
        for (std::size_t start = 0; start < points.size(); start += 4096) {
            const std::size_t n = std::min<std::size_t>(4096, points.size() - start);
            std::byte* at = buffer.data();
            for (std::size_t i = 0; i < n; ++i) {
                const Point& p = points[start + i];
                for (const FieldInfo& f : chosen) {
                    switch (f.field) {
                    case Field::x: detail::store_le<float>(at, p.x_m); break;
                    case Field::y: detail::store_le<float>(at, p.y_m); break;
                    case Field::z: detail::store_le<float>(at, p.z_m); break;
                    case Field::intensity: detail::store_le<float>(at, p.intensity); break;
                    case Field::t: detail::store_le<float>(at, p.t_s); break;
                    case Field::scan: detail::store_le<std::uint32_t>(at, p.scan); break;
                    case Field::beam: detail::store_le<std::uint16_t>(at, p.beam); break;
                    }
                    at += datatype_size(f.datatype);
                }
            }
            out.write(reinterpret_cast<const char*>(buffer.data()), static_cast<std::streamsize>(n * step));
        }
    } else {
        std::string line;
        for (const Point& p : points) {
            line.clear();
            for (const FieldInfo& f : chosen) append_text(line, p, f.field);
            line += '\n';
            out << line;
        }
    }
    out.flush();
    return static_cast<bool>(out);
}

}  // namespace r2d::client
