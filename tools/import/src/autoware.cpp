#include "hdmap/tools/import/autoware.hpp"

#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <set>

#include "file_util.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/import/tile_accumulator.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using internal::FormatDouble;
using internal::JoinPath;

constexpr uint64_t kMaxMetadataBytes = 64ull << 20;
constexpr double kCellTolerance = 1e-3;  // m: points this close outside a declared cell count as inside

std::string NumberText(double v) {
  if (v == std::floor(v) && std::abs(v) < 9e15) return std::to_string(static_cast<long long>(v));
  return FormatDouble(v);
}

Result<double> MetaNumber(const YAML::Node& n, const std::string& key) {
  double v = 0;
  if (!n.IsScalar() || !YAML::convert<double>::decode(n, v) || !std::isfinite(v)) {
    return Status::InvalidArgument(std::string(kAutowareMetadataFileName) + ": " + key + ": expected a finite number");
  }
  return v;
}

// --- binary PCD writing ------------------------------------------------------------------------

struct PcdField {
  const char* name;
  char type;  // 'F' float32, 'U' uint32
};

std::string PcdHeader(const std::vector<PcdField>& fields, size_t points) {
  std::string names, sizes, types, counts;
  for (const auto& f : fields) {
    names += std::string(" ") + f.name;
    sizes += " 4";
    types += std::string(" ") + f.type;
    counts += " 1";
  }
  const std::string n = std::to_string(points);
  return "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS" + names + "\nSIZE" + sizes + "\nTYPE" +
         types + "\nCOUNT" + counts + "\nWIDTH " + n + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " + n +
         "\nDATA binary\n";
}

void AppendF(std::string* s, double v) {
  const float f = static_cast<float>(v);
  char b[4];
  std::memcpy(b, &f, 4);
  s->append(b, 4);
}

void AppendU(std::string* s, uint32_t v) {
  char b[4];
  std::memcpy(b, &v, 4);
  s->append(b, 4);
}

Status RemoveFile(const std::string& p) {
  if (::unlink(p.c_str()) != 0 && errno != ENOENT) {
    return Status::Unavailable("cannot remove " + p + ": " + std::strerror(errno));
  }
  return Status::Ok();
}

}  // namespace

Result<AutowareMetadata> ParseAutowareMetadata(const std::string& text) {
  const std::string name = kAutowareMetadataFileName;
  HDMAP_RETURN_IF_ERROR(internal::CheckYamlNesting(text, 16, name));
  try {
    const YAML::Node root = YAML::Load(text);
    if (!root.IsMap()) return Status::InvalidArgument(name + ": not a YAML mapping");
    AutowareMetadata m;
    bool have_x = false, have_y = false;
    std::set<std::string> seen;
    for (const auto& kv : root) {
      if (!kv.first.IsScalar()) return Status::InvalidArgument(name + ": a key is not a string");
      const std::string key = kv.first.Scalar();
      if (!seen.insert(key).second) return Status::InvalidArgument(name + ": " + key + ": duplicate key");
      if (key == "x_resolution" || key == "y_resolution") {
        HDMAP_ASSIGN_OR_RETURN(double v, MetaNumber(kv.second, key));
        if (!(v > 0)) return Status::InvalidArgument(name + ": " + key + ": must be > 0");
        (key == "x_resolution" ? m.x_resolution : m.y_resolution) = v;
        (key == "x_resolution" ? have_x : have_y) = true;
        continue;
      }
      if (key.empty() || key.find('/') != std::string::npos || key.find('\\') != std::string::npos || key == "." ||
          key == "..") {
        return Status::InvalidArgument(name + ": '" + key + "': expected a PCD file name without a directory");
      }
      if (!kv.second.IsSequence() || kv.second.size() != 2) {
        return Status::InvalidArgument(name + ": " + key + ": expected [min_x, min_y]");
      }
      AutowareCell c;
      c.file = key;
      HDMAP_ASSIGN_OR_RETURN(c.min_x, MetaNumber(kv.second[0], key + "[0]"));
      HDMAP_ASSIGN_OR_RETURN(c.min_y, MetaNumber(kv.second[1], key + "[1]"));
      m.cells.push_back(c);
    }
    if (!have_x) return Status::InvalidArgument(name + ": x_resolution: missing");
    if (!have_y) return Status::InvalidArgument(name + ": y_resolution: missing");
    std::sort(m.cells.begin(), m.cells.end(),
              [](const AutowareCell& a, const AutowareCell& b) { return internal::NaturalLess(a.file, b.file); });
    return m;
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(name + ": not valid YAML: " + e.what());
  }
}

std::string AutowareMetadataToYaml(const AutowareMetadata& m) {
  std::string s = "x_resolution: " + NumberText(m.x_resolution) + "\n";
  s += "y_resolution: " + NumberText(m.y_resolution) + "\n";
  for (const auto& c : m.cells) {
    s += internal::YamlQuote(c.file) + ": [" + NumberText(c.min_x) + ", " + NumberText(c.min_y) + "]\n";
  }
  return s;
}

Result<AutowareImportSummary> ImportAutowareMap(const std::string& dir, const std::string& out_map_dir,
                                                const AutowareImportOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!internal::IsDirectory(dir)) return Status::NotFound("no such Autoware map folder: " + dir);
  if (!(o.voxel_m >= 0) || !std::isfinite(o.voxel_m)) return Status::InvalidArgument("voxel size must be >= 0");
  HDMAP_RETURN_IF_ERROR(o.tiles.Validate().WithContext("tile config"));
  const std::string proj_path = JoinPath(dir, kProjectorInfoFileName);
  if (!internal::IsRegularFile(proj_path)) {
    return Status::NotFound(dir + ": no " + std::string(kProjectorInfoFileName) + " (the map frame's geo-reference)");
  }
  HDMAP_ASSIGN_OR_RETURN(core::ProjectorInfo projector, ReadProjectorInfoFile(proj_path));

  AutowareImportSummary sum;
  const std::vector<std::string> pcd_dirs = {JoinPath(dir, kAutowarePcdDirName), JoinPath(dir, "pointcloud_map"), dir};
  for (const std::string& d : pcd_dirs) {
    const std::string p = JoinPath(d, kAutowareMetadataFileName);
    if (internal::IsRegularFile(p)) {
      sum.metadata_path = p;
      break;
    }
  }
  std::vector<std::string> files;  // full paths
  std::vector<AutowareCell> cells;
  AutowareMetadata meta;
  if (!sum.metadata_path.empty()) {
    HDMAP_ASSIGN_OR_RETURN(std::string text, internal::ReadFileBounded(sum.metadata_path, kMaxMetadataBytes));
    auto parsed = ParseAutowareMetadata(text);
    if (!parsed.ok()) return parsed.status().WithContext(sum.metadata_path);
    meta = *parsed;
    if (meta.cells.empty()) return Status::InvalidArgument(sum.metadata_path + ": lists no PCD files");
    // Files are matched by name, as Autoware does: first in the metadata's folder, then the usual ones.
    std::vector<std::string> search = {fs::path(sum.metadata_path).parent_path().string()};
    for (const auto& d : pcd_dirs) {
      if (std::find(search.begin(), search.end(), d) == search.end()) search.push_back(d);
    }
    for (const auto& c : meta.cells) {
      std::string found;
      for (const auto& d : search) {
        if (internal::IsRegularFile(JoinPath(d, c.file))) {
          found = JoinPath(d, c.file);
          break;
        }
      }
      if (found.empty()) {
        return Status::NotFound(sum.metadata_path + " lists " + c.file + ", which is in none of " + search[0] +
                                (search.size() > 1 ? ", " + search[1] : std::string()) +
                                (search.size() > 2 ? ", " + search[2] : std::string()));
      }
      files.push_back(found);
      cells.push_back(c);
    }
    sum.pcd_dir = fs::path(files.front()).parent_path().string();
    auto present = internal::ListFiles(sum.pcd_dir, ".pcd");
    if (present.ok()) {
      std::set<std::string> listed;
      for (const auto& c : meta.cells) listed.insert(c.file);
      for (const auto& f : *present) sum.unlisted_files += listed.count(f) ? 0 : 1;
    }
  } else {
    const std::string single = JoinPath(dir, kAutowarePcdDirName);
    if (!internal::IsRegularFile(single)) {
      return Status::NotFound(dir + ": no " + std::string(kAutowareMetadataFileName) + " (looked in " + pcd_dirs[0] +
                              ", " + pcd_dirs[1] + ", " + pcd_dirs[2] + ") and no single " + kAutowarePcdDirName +
                              " file");
    }
    files.push_back(single);
    sum.pcd_dir = dir;
  }

  MapDirInfo info;
  fs::path dp = fs::path(dir);
  if (!dp.has_filename()) dp = dp.parent_path();
  info.map_id = o.map_id.empty() ? dp.filename().string() : o.map_id;
  if (info.map_id.empty()) info.map_id = "autoware";
  info.tiles = o.tiles;
  info.projector = projector;
  info.frame = "autoware map frame";
  info.source = "import autoware " + dir + " (" + std::to_string(files.size()) + " PCD files)";
  MapDirWriterOptions wo;
  wo.overwrite = o.overwrite;
  wo.sync = o.sync;
  HDMAP_ASSIGN_OR_RETURN(auto writer, MapDirWriter::Create(out_map_dir, info, wo));
  TileAccumulator acc(writer.get(), o.max_resident_tiles);
  for (size_t i = 0; i < files.size(); ++i) {
    HDMAP_ASSIGN_OR_RETURN(Cloud c, ReadCloud(files[i]));
    sum.points += c.points.size();
    if (!cells.empty()) {
      const AutowareCell& cell = cells[i];
      for (const auto& p : c.points) {
        if (p.x() < cell.min_x - kCellTolerance || p.x() > cell.min_x + meta.x_resolution + kCellTolerance ||
            p.y() < cell.min_y - kCellTolerance || p.y() > cell.min_y + meta.y_resolution + kCellTolerance) {
          ++sum.points_outside_cells;
        }
      }
    }
    const core::Points pts = o.voxel_m > 0 ? core::VoxelDownsample(c.points, o.voxel_m) : std::move(c.points);
    HDMAP_ASSIGN_OR_RETURN(size_t inserted, acc.Insert(pts, o.job_id));
    sum.points_inserted += inserted;
    ++sum.files;
  }
  HDMAP_RETURN_IF_ERROR(acc.Flush());
  sum.peak_resident_tiles = acc.peak_resident_tiles();
  HDMAP_RETURN_IF_ERROR(writer->Finish());
  HDMAP_ASSIGN_OR_RETURN(MapDir out, MapDir::Open(out_map_dir));
  sum.tiles = out.tiles().size();
  sum.cells_per_layer.assign(o.tiles.ndt_resolutions.size(), 0);
  for (const auto& e : out.tiles()) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile t, out.LoadTile(e.key));
    for (size_t l = 0; l < t.num_layers(); ++l) sum.cells_per_layer[l] += t.NumCells(l);
  }
  sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

Result<AutowareExportSummary> ExportAutowareMap(const std::string& map_dir, const std::string& out_dir,
                                                const AutowareExportOptions& o) {
  HDMAP_ASSIGN_OR_RETURN(MapDir map, MapDir::Open(map_dir));
  const core::TileConfig& tc = map.info().tiles;
  size_t layer = 0;
  if (o.layer < 0) {
    for (size_t l = 1; l < tc.ndt_resolutions.size(); ++l) {
      if (tc.ndt_resolutions[l] < tc.ndt_resolutions[layer]) layer = l;
    }
  } else {
    layer = static_cast<size_t>(o.layer);
    if (layer >= tc.ndt_resolutions.size()) {
      return Status::InvalidArgument("the map has " + std::to_string(tc.ndt_resolutions.size()) +
                                     " NDT layers; no layer " + std::to_string(o.layer));
    }
  }
  if (o.min_count < 2) return Status::InvalidArgument("min_count must be >= 2 (a covariance needs two points)");
  if (tc.tile_size != std::floor(tc.tile_size)) {
    return Status::InvalidArgument("tile size " + FormatDouble(tc.tile_size) +
                                   " m is not a whole number: Autoware reads integer cell bounds");
  }
  AutowareExportSummary sum;
  sum.resolution_m = tc.ndt_resolutions[layer];
  sum.pcd_dir = JoinPath(out_dir, kAutowarePcdDirName);
  sum.metadata_path = JoinPath(out_dir, kAutowareMetadataFileName);
  sum.projector_path = JoinPath(out_dir, kProjectorInfoFileName);
  if (internal::IsRegularFile(sum.metadata_path) && !o.overwrite) {
    return Status::AlreadyExists(out_dir + " already holds an Autoware map (" + kAutowareMetadataFileName + ")");
  }
  HDMAP_RETURN_IF_ERROR(internal::MakeDirectories(sum.pcd_dir));
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> old, internal::ListFiles(sum.pcd_dir, ".pcd"));
  if (!old.empty() && !o.overwrite) {
    return Status::AlreadyExists(sum.pcd_dir + " already holds PCD files");
  }
  // Metadata first, so an interrupted overwrite never leaves old metadata over new files.
  HDMAP_RETURN_IF_ERROR(RemoveFile(sum.metadata_path));
  for (const auto& f : old) HDMAP_RETURN_IF_ERROR(RemoveFile(JoinPath(sum.pcd_dir, f)));

  AutowareMetadata meta;
  meta.x_resolution = meta.y_resolution = tc.tile_size;
  const double res = sum.resolution_m;
  const bool sigma = o.points == AutowareExportPoints::kSigma;
  const std::vector<PcdField> fields =
      sigma
          ? std::vector<PcdField>{{"x", 'F'}, {"y", 'F'}, {"z", 'F'}}
          : std::vector<PcdField>{{"x", 'F'},      {"y", 'F'},      {"z", 'F'},      {"count", 'U'},  {"cov_xx", 'F'},
                                  {"cov_xy", 'F'}, {"cov_xz", 'F'}, {"cov_yy", 'F'}, {"cov_yz", 'F'}, {"cov_zz", 'F'}};
  for (const auto& entry : map.tiles()) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile tile, map.LoadTile(entry.key));
    std::string body;
    size_t npts = 0;
    for (const core::KeyedStats& ks : tile.SortedCells(layer)) {
      if (ks.stats.count < o.min_count) {
        ++sum.cells_skipped;
        continue;
      }
      const core::Vec3 centre = (ks.key.cast<double>() + core::Vec3::Constant(0.5)) * res;
      const core::Vec3 mean = centre + ks.stats.Mean();
      const core::Mat3 cov = ks.stats.Covariance();
      ++sum.cells;
      if (sigma) {
        // The 2³ design μ + Σᵢ ±sqrt(7/8 · λᵢ) · eᵢ: mean μ and unbiased covariance exactly the cell's,
        // at 0.94 σ per axis (the closest a point set with that covariance can stay to its mean).
        Eigen::SelfAdjointEigenSolver<core::Mat3> es(cov);
        core::Vec3 d;
        for (int i = 0; i < 3; ++i) d[i] = std::sqrt(0.875 * std::max(0.0, es.eigenvalues()[i]));
        for (int corner = 0; corner < 8; ++corner) {
          core::Vec3 p = mean;
          for (int i = 0; i < 3; ++i) p += ((corner >> i) & 1 ? d[i] : -d[i]) * es.eigenvectors().col(i);
          AppendF(&body, p.x());
          AppendF(&body, p.y());
          AppendF(&body, p.z());
          ++npts;
        }
      } else {
        AppendF(&body, mean.x());
        AppendF(&body, mean.y());
        AppendF(&body, mean.z());
        AppendU(&body, static_cast<uint32_t>(std::min<uint64_t>(ks.stats.count, UINT32_MAX)));
        for (const double v : {cov(0, 0), cov(0, 1), cov(0, 2), cov(1, 1), cov(1, 2), cov(2, 2)}) AppendF(&body, v);
        ++npts;
      }
    }
    if (npts == 0) continue;
    const std::string name = std::to_string(entry.key.ix) + "_" + std::to_string(entry.key.iy) + ".pcd";
    HDMAP_RETURN_IF_ERROR(
        internal::WriteFileAtomic(JoinPath(sum.pcd_dir, name), PcdHeader(fields, npts) + body, o.sync));
    meta.cells.push_back({name, entry.key.ix * tc.tile_size, entry.key.iy * tc.tile_size});
    sum.points += npts;
    ++sum.files;
  }
  if (sum.files == 0) {
    return Status::InvalidArgument(map_dir + ": no cell of layer " + std::to_string(layer) + " has " +
                                   std::to_string(o.min_count) + " or more points: nothing to export");
  }
  if (o.sync) HDMAP_RETURN_IF_ERROR(internal::SyncDirectory(sum.pcd_dir));
  HDMAP_RETURN_IF_ERROR(WriteProjectorInfoFile(sum.projector_path, map.info().projector));
  HDMAP_RETURN_IF_ERROR(internal::WriteFileAtomic(sum.metadata_path, AutowareMetadataToYaml(meta), o.sync));
  if (o.sync) HDMAP_RETURN_IF_ERROR(internal::SyncDirectory(out_dir));
  return sum;
}

}  // namespace hdmap::tools
