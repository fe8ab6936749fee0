#include "hdmap/tools/cloud_io.hpp"

#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>

namespace hdmap::tools {
namespace {

std::string Lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

Result<Cloud> ReadBin(const std::string& path, BinFields fields) {
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return Status::NotFound("cannot read " + path + ": " + ec.message());
  const bool fits16 = size % 16 == 0, fits12 = size % 12 == 0;
  Cloud out;
  size_t stride = 16;
  if (fields == BinFields::kXyz) {
    stride = 12;
  } else if (fields == BinFields::kAuto) {
    if (fits16) {
      stride = 16;
      if (fits12) out.note = path + ": size fits both 16-byte x y z i and 12-byte x y z records; assumed x y z i";
    } else if (fits12) {
      stride = 12;
      out.note = path + ": size fits only 12-byte x y z records; assumed x y z";
    }
  }
  if (size % stride != 0) {
    return Status::InvalidArgument(path + ": size " + std::to_string(size) + " is not a multiple of the " +
                                   std::to_string(stride) + "-byte record");
  }
  if (size > (1ull << 31)) return Status::InvalidArgument(path + ": larger than 2 GiB");
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot open " + path);
  std::vector<float> buf(size / sizeof(float));
  in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(size));
  if (!in) return Status::DataLoss("short read from " + path);
  const size_t nf = stride / sizeof(float);
  out.points.reserve(buf.size() / nf);
  if (nf == 4) out.intensity.reserve(buf.size() / nf);
  for (size_t i = 0; i + nf <= buf.size(); i += nf) {
    out.points.emplace_back(buf[i], buf[i + 1], buf[i + 2]);
    if (nf == 4) out.intensity.push_back(buf[i + 3]);
  }
  return out;
}

// PCL's reader trusts the file (a headerless file crashes PCDReader::read): check the header
// and that the declared data fits in the file before PCL parses the body.
Status CheckPcdHeader(const std::string& path) {
  pcl::PCDReader reader;
  pcl::PCLPointCloud2 blob;
  Eigen::Vector4f origin;
  Eigen::Quaternionf orientation;
  int version = 0, data_type = 0;
  unsigned int data_idx = 0;
  int rc = -1;
  try {
    rc = reader.readHeader(path, blob, origin, orientation, version, data_type, data_idx);
  } catch (const std::exception& e) {
    return Status::DataLoss(path + ": bad PCD header: " + e.what());
  }
  if (rc < 0) return Status::DataLoss(path + ": not a PCD file (bad header)");
  bool x = false, y = false, z = false;
  for (const auto& f : blob.fields) {
    x |= f.name == "x";
    y |= f.name == "y";
    z |= f.name == "z";
  }
  if (!x || !y || !z) return Status::DataLoss(path + ": PCD has no x y z fields");
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) return Status::NotFound("cannot read " + path);
  const uint64_t body = static_cast<uint64_t>(blob.width) * blob.height * blob.point_step;
  if (data_type == 1 && data_idx + body > size) {  // binary
    return Status::DataLoss(path + ": PCD declares " + std::to_string(body) + " data bytes, file is truncated");
  }
  if (data_type == 2 && data_idx + 8 > size) return Status::DataLoss(path + ": truncated compressed PCD");
  return Status::Ok();
}

// One scalar field of a PCLPointCloud2 record.
struct Field {
  size_t offset = 0;
  uint8_t datatype = 0;
  std::string name;
};

size_t FieldBytes(uint8_t datatype) {
  switch (datatype) {
    case pcl::PCLPointField::INT8:
    case pcl::PCLPointField::UINT8:
      return 1;
    case pcl::PCLPointField::INT16:
    case pcl::PCLPointField::UINT16:
      return 2;
    case pcl::PCLPointField::INT32:
    case pcl::PCLPointField::UINT32:
    case pcl::PCLPointField::FLOAT32:
      return 4;
    case pcl::PCLPointField::FLOAT64:
      return 8;
    default:
      return 0;
  }
}

bool IsFloat(uint8_t datatype) {
  return datatype == pcl::PCLPointField::FLOAT32 || datatype == pcl::PCLPointField::FLOAT64;
}

double ReadValue(const uint8_t* p, uint8_t datatype) {
  auto get = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));
    return static_cast<double>(v);
  };
  switch (datatype) {
    case pcl::PCLPointField::INT8:
      return get(int8_t{});
    case pcl::PCLPointField::UINT8:
      return get(uint8_t{});
    case pcl::PCLPointField::INT16:
      return get(int16_t{});
    case pcl::PCLPointField::UINT16:
      return get(uint16_t{});
    case pcl::PCLPointField::INT32:
      return get(int32_t{});
    case pcl::PCLPointField::UINT32:
      return get(uint32_t{});
    case pcl::PCLPointField::FLOAT32:
      return get(float{});
    default:
      return get(double{});
  }
}

// The first of `names` the cloud has, checked to fit its record. nullopt when none is there.
Result<std::optional<Field>> FindField(const pcl::PCLPointCloud2& blob, std::initializer_list<const char*> names,
                                       const std::string& path) {
  for (const char* name : names) {
    for (const auto& f : blob.fields) {
      if (f.name != name) continue;
      const size_t bytes = FieldBytes(f.datatype);
      if (bytes == 0 || static_cast<size_t>(f.offset) + bytes > blob.point_step) {
        return Status::DataLoss(path + ": field '" + f.name + "' does not fit the " + std::to_string(blob.point_step) +
                                "-byte point record");
      }
      return std::optional<Field>(Field{f.offset, f.datatype, f.name});
    }
  }
  return std::optional<Field>();
}

// x y z and the optional fields of a cloud PCL has parsed into a blob.
Result<Cloud> FromBlob(const pcl::PCLPointCloud2& blob, const std::string& path) {
  const size_t n = static_cast<size_t>(blob.width) * blob.height;
  if (blob.point_step == 0 || blob.data.size() < n * blob.point_step) {
    return Status::DataLoss(path + ": " + std::to_string(n) + " points do not fit the " +
                            std::to_string(blob.data.size()) + " data bytes");
  }
  HDMAP_ASSIGN_OR_RETURN(auto fx, FindField(blob, {"x"}, path));
  HDMAP_ASSIGN_OR_RETURN(auto fy, FindField(blob, {"y"}, path));
  HDMAP_ASSIGN_OR_RETURN(auto fz, FindField(blob, {"z"}, path));
  if (!fx || !fy || !fz) return Status::DataLoss(path + ": the cloud has no x y z fields");
  HDMAP_ASSIGN_OR_RETURN(auto fi, FindField(blob, {"intensity", "i"}, path));
  HDMAP_ASSIGN_OR_RETURN(auto ft, FindField(blob, {"time", "t", "timestamp"}, path));
  HDMAP_ASSIGN_OR_RETURN(auto fr, FindField(blob, {"ring", "laser_id"}, path));
  Cloud out;
  out.points.resize(n);
  if (fi) out.intensity.resize(n);
  if (ft) out.time_s.resize(n);
  if (fr) out.ring.resize(n);
  double tmin = std::numeric_limits<double>::infinity(), tmax = -tmin;
  for (size_t i = 0; i < n; ++i) {
    const uint8_t* rec = blob.data.data() + i * blob.point_step;
    out.points[i] = core::Vec3(ReadValue(rec + fx->offset, fx->datatype), ReadValue(rec + fy->offset, fy->datatype),
                               ReadValue(rec + fz->offset, fz->datatype));
    if (fi) out.intensity[i] = static_cast<float>(ReadValue(rec + fi->offset, fi->datatype));
    if (ft) {
      const double t = ReadValue(rec + ft->offset, ft->datatype);
      out.time_s[i] = t;
      if (std::isfinite(t)) tmin = std::min(tmin, t), tmax = std::max(tmax, t);
    }
    if (fr) {
      const double r = ReadValue(rec + fr->offset, fr->datatype);
      if (!(r >= 0 && r <= 65535)) {
        return Status::DataLoss(path + ": point " + std::to_string(i) + " has ring " + std::to_string(r) +
                                " (must be 0..65535)");
      }
      out.ring[i] = static_cast<uint16_t>(r);
    }
  }
  if (ft) {
    // Seconds for floating-point fields unless they span more than a sweep could; integers are ns.
    const bool ns = !IsFloat(ft->datatype) || (tmax - tmin > 10.0);
    if (ns) {
      for (double& t : out.time_s) t *= 1e-9;
    }
    out.note = path + ": per-point time from field '" + ft->name + "' read as " + (ns ? "nanoseconds" : "seconds");
  }
  return out;
}

}  // namespace

Result<Cloud> ReadCloud(const std::string& path, const CloudReadOptions& options) {
  if (!std::filesystem::exists(path)) return Status::NotFound("no such file: " + path);
  const std::string ext = Lower(std::filesystem::path(path).extension().string());
  if (ext == ".bin") return ReadBin(path, options.bin_fields);
  pcl::PCLPointCloud2 blob;
  int rc = -1;
  try {
    if (ext == ".pcd") {
      HDMAP_RETURN_IF_ERROR(CheckPcdHeader(path));
      rc = pcl::io::loadPCDFile(path, blob);
    } else if (ext == ".ply") {
      rc = pcl::io::loadPLYFile(path, blob);
    } else {
      return Status::InvalidArgument(path + ": unknown point cloud extension (use .pcd, .ply or .bin)");
    }
  } catch (const std::exception& e) {
    return Status::DataLoss(path + ": " + e.what());
  }
  if (rc < 0) return Status::DataLoss("cannot parse " + path);
  return FromBlob(blob, path);
}

Status WritePcd(const std::string& path, const core::Points& points) {
  pcl::PointCloud<pcl::PointXYZ> cloud;
  cloud.reserve(points.size());
  for (const auto& p : points) {
    cloud.push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  }
  try {
    if (pcl::io::savePCDFileBinary(path, cloud) < 0) return Status::Unavailable("cannot write " + path);
  } catch (const std::exception& e) {
    return Status::Unavailable("cannot write " + path + ": " + e.what());
  }
  return Status::Ok();
}

Result<core::Pose> ReadMatrixFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound("cannot open " + path);
  std::vector<double> v;
  std::string line;
  while (std::getline(in, line)) {
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    std::istringstream ls(line);
    std::string tok;
    while (ls >> tok) {
      try {
        size_t used = 0;
        v.push_back(std::stod(tok, &used));
        if (used != tok.size()) throw std::invalid_argument(tok);
      } catch (const std::exception&) {
        return Status::InvalidArgument(path + ": not a number: '" + tok + "'");
      }
    }
  }
  if (v.size() != 16) {
    return Status::InvalidArgument(path + ": expected 16 numbers (4x4 row-major), found " + std::to_string(v.size()));
  }
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[static_cast<size_t>(r * 4 + c)];
  if (!m.allFinite()) return Status::InvalidArgument(path + ": matrix is not finite");
  core::Pose T;
  T.matrix() = m;
  // Re-orthonormalize the rotation (files carry 6-9 digits).
  Eigen::Quaterniond q(T.linear());
  T.linear() = q.normalized().toRotationMatrix();
  return T;
}

}  // namespace hdmap::tools
