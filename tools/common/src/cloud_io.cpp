#include "hdmap/tools/cloud_io.hpp"

#include <pcl/io/pcd_io.h>
#include <pcl/io/ply_io.h>
#include <pcl/point_types.h>

#include <filesystem>
#include <fstream>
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
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot open " + path);
  std::vector<float> buf(size / sizeof(float));
  in.read(reinterpret_cast<char*>(buf.data()), static_cast<std::streamsize>(size));
  if (!in) return Status::DataLoss("short read from " + path);
  const size_t nf = stride / sizeof(float);
  out.points.reserve(buf.size() / nf);
  for (size_t i = 0; i + nf <= buf.size(); i += nf) out.points.emplace_back(buf[i], buf[i + 1], buf[i + 2]);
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

}  // namespace

Result<Cloud> ReadCloud(const std::string& path, const CloudReadOptions& options) {
  if (!std::filesystem::exists(path)) return Status::NotFound("no such file: " + path);
  const std::string ext = Lower(std::filesystem::path(path).extension().string());
  if (ext == ".bin") return ReadBin(path, options.bin_fields);
  pcl::PointCloud<pcl::PointXYZ> cloud;
  int rc = -1;
  try {
    if (ext == ".pcd") {
      HDMAP_RETURN_IF_ERROR(CheckPcdHeader(path));
      rc = pcl::io::loadPCDFile(path, cloud);
    } else if (ext == ".ply") {
      rc = pcl::io::loadPLYFile(path, cloud);
    } else {
      return Status::InvalidArgument(path + ": unknown point cloud extension (use .pcd, .ply or .bin)");
    }
  } catch (const std::exception& e) {
    return Status::DataLoss(path + ": " + e.what());
  }
  if (rc < 0) return Status::DataLoss("cannot parse " + path);
  Cloud out;
  out.points.reserve(cloud.size());
  for (const auto& p : cloud.points) out.points.emplace_back(p.x, p.y, p.z);
  return out;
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
