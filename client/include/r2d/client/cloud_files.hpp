// Point clouds to files that mapping tools read: PLY (ascii or binary little-endian; CloudCompare,
// MeshLab, Open3D) and PCD v0.7 (ascii or binary; PCL), with the protocol's fields (x, y, z,
// intensity, t as float32, scan as uint32, beam as uint16) or a subset of them. The exact layout
// is documented in docs/r2dctl.md ("Files written by record").
#pragma once

#include "r2d/client/protocol.hpp"

#include <ostream>
#include <span>

namespace r2d::client {

enum class CloudFileFormat : std::uint8_t { ply, pcd };

/// Writes `points` with the fields in `fields` (canonical order). Returns false when the stream
/// failed. PCD gets WIDTH = number of points, HEIGHT 1, VIEWPOINT 0 0 0 1 0 0 0.
bool write_cloud_file(std::ostream& out, CloudFileFormat format, bool binary, std::span<const Point> points, FieldSet fields);

}  // namespace r2d::client
