// hdmapctl tiles inspect|export: look into a tile blob file (either profile of storage/codec) and
// write an NDT layer's cells as a PCD for viewing. Usage in docs/cli.md.
#include "tile_file_cmd.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <algorithm>
#include <cinttypes>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <memory>
#include <sstream>

#include "hdmap/codec/tile_codec.hpp"

namespace hdmap::cli {
namespace {

namespace fs = std::filesystem;

struct TileFileFlags {
  std::string file, pcd;
  int layer = -1;  // -1: the finest
  uint64_t min_count = 2;
  bool overwrite = false;
};

// A bad tile file is bad input (exit 3) whatever the codec's code (an unsupported format
// version is INVALID_ARGUMENT there, but here it is still the file that is wrong).
int InputError(const std::string& file, const Status& s) {
  std::fprintf(stderr, "hdmapctl: %s: %s: %s\n", std::string(StatusCodeName(s.code())).c_str(), file.c_str(),
               s.message().c_str());
  return kExitInput;
}

Result<std::string> ReadBlob(const std::string& path, uint64_t max_bytes) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return Status::NotFound("no such file");
  const uintmax_t size = fs::file_size(path, ec);
  if (ec) return Status::NotFound("cannot read the file size: " + ec.message());
  if (size > max_bytes) {
    return Status::DataLoss(std::to_string(size) + " bytes, more than a tile blob may hold (" +
                            std::to_string(max_bytes) + ")");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot open the file");
  std::string bytes(static_cast<size_t>(size), '\0');
  if (!in.read(bytes.data(), static_cast<std::streamsize>(bytes.size())))
    return Status::DataLoss("cannot read the file");
  return bytes;
}

struct LoadedTile {
  std::string bytes;
  codec::DecodedTile decoded;
};

// Reads and fully decodes (hash checked) a tile file; on error prints it and sets *exit_code.
std::unique_ptr<LoadedTile> LoadTile(const std::string& file, int* exit_code) {
  const codec::DecodeOptions opts;
  auto bytes = ReadBlob(file, opts.max_bytes);
  if (!bytes.ok()) {
    *exit_code = InputError(file, bytes.status());
    return nullptr;
  }
  auto d = codec::DecodeTile(*bytes, opts);
  if (!d.ok()) {
    *exit_code = InputError(file, d.status());
    return nullptr;
  }
  return std::make_unique<LoadedTile>(LoadedTile{std::move(*bytes), std::move(*d)});
}

std::string Hex64(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016" PRIx64, v);
  return buf;
}

struct LayerSummary {
  double resolution_m = 0;
  uint32_t cells = 0, bytes = 0;
  uint64_t points = 0;  // Σ count (compact: counts are rounded to quarter-octaves)
  uint64_t min_count = 0, max_count = 0;
  core::Vec3 lo = core::Vec3::Zero(), hi = core::Vec3::Zero();  // voxel extents, map frame
};

LayerSummary Summarize(const codec::DecodedTile& d, size_t li) {
  LayerSummary s;
  s.resolution_m = d.header.layers[li].resolution_m;
  s.cells = d.header.layers[li].cells;
  s.bytes = d.header.layers[li].bytes;
  const auto cells = d.tile.SortedCells(li);
  if (cells.empty()) return s;
  Eigen::Vector3i kmin = cells.front().key, kmax = cells.front().key;
  s.min_count = std::numeric_limits<uint64_t>::max();
  for (const auto& c : cells) {
    kmin = kmin.cwiseMin(c.key);
    kmax = kmax.cwiseMax(c.key);
    s.points += c.stats.count;
    s.min_count = std::min(s.min_count, c.stats.count);
    s.max_count = std::max(s.max_count, c.stats.count);
  }
  s.lo = kmin.cast<double>() * s.resolution_m;
  s.hi = (kmax.cast<double>() + core::Vec3::Ones()) * s.resolution_m;
  return s;
}

int RunInspect(const TileFileFlags& f, const GlobalOptions& g) {
  int code = kExitOk;
  const auto t = LoadTile(f.file, &code);
  if (!t) return code;
  const codec::TileHeader& h = t->decoded.header;
  std::vector<LayerSummary> layers;
  for (size_t li = 0; li < h.layers.size(); ++li) layers.push_back(Summarize(t->decoded, li));
  const double x0 = h.key.ix * h.tile_size, y0 = h.key.iy * h.tile_size;
  const std::string content_hash = codec::ContentHash(t->bytes);
  if (g.json) {
    nlohmann::json jl = nlohmann::json::array();
    for (const auto& l : layers) {
      nlohmann::json o = {{"resolution", l.resolution_m}, {"cells", l.cells},         {"bytes", l.bytes},
                          {"points", l.points},           {"min_count", l.min_count}, {"max_count", l.max_count}};
      o["bbox"] = l.cells ? nlohmann::json{l.lo.x(), l.lo.y(), l.lo.z(), l.hi.x(), l.hi.y(), l.hi.z()}
                          : nlohmann::json(nullptr);
      jl.push_back(o);
    }
    nlohmann::json prov = nlohmann::json::object();
    for (const auto& [job, n] : t->decoded.tile.provenance()) prov[job] = n;
    PrintJson({{"file", f.file},
               {"bytes", t->bytes.size()},
               {"content_hash", content_hash},
               {"magic", "HDMT"},
               {"format_version", h.format_version},
               {"profile", codec::ProfileName(h.profile)},
               {"map_id", h.map_id},
               {"key", {h.key.ix, h.key.iy}},
               {"tile_size", h.tile_size},
               {"tile_bbox", {x0, y0, x0 + h.tile_size, y0 + h.tile_size}},
               {"header_bytes", h.header_size},
               {"payload_bytes", h.payload_size},
               {"payload_hash", Hex64(h.payload_hash)},
               {"layers", jl},
               {"evidence",
                {{"resolution", h.evidence.resolution_m}, {"cells", h.evidence.cells}, {"bytes", h.evidence.bytes}}},
               {"provenance", prov}});
    return kExitOk;
  }
  std::cout << f.file << ": " << t->bytes.size() << " bytes, content hash " << content_hash << "\n"
            << "  magic HDMT, format v" << h.format_version << ", profile " << codec::ProfileName(h.profile)
            << ", map '" << h.map_id << "'\n"
            << "  tile (" << h.key.ix << ", " << h.key.iy << "), size " << h.tile_size << " m: x " << x0 << " .. "
            << x0 + h.tile_size << ", y " << y0 << " .. " << y0 + h.tile_size << "\n"
            << "  header " << h.header_size << " B, payload " << h.payload_size << " B, hash " << Hex64(h.payload_hash)
            << " (verified)\n";
  for (size_t li = 0; li < layers.size(); ++li) {
    const auto& l = layers[li];
    std::cout << "  layer " << li << ": " << l.resolution_m << " m, " << l.cells << " cells, " << l.bytes << " B, "
              << l.points << " points";
    if (l.cells) {
      std::cout << " (count " << l.min_count << " .. " << l.max_count << "), bbox [" << l.lo.x() << ", " << l.lo.y()
                << ", " << l.lo.z() << "] .. [" << l.hi.x() << ", " << l.hi.y() << ", " << l.hi.z() << "]";
    }
    std::cout << "\n";
  }
  std::cout << "  evidence: " << h.evidence.resolution_m << " m, " << h.evidence.cells << " cells, " << h.evidence.bytes
            << " B\n";
  std::cout << "  provenance: " << t->decoded.tile.provenance().size() << " jobs\n";
  for (const auto& [job, n] : t->decoded.tile.provenance())
    std::cout << "    " << job << ": " << n << " observations\n";
  return kExitOk;
}

// Fields of the exported PCD, in order: x y z (cell mean, map frame), the covariance's upper
// triangle c00 c01 c02 c11 c12 c22 (m², unbiased, unregularized) as float32, count as uint32.
constexpr const char* kFloatFields[] = {"x", "y", "z", "c00", "c01", "c02", "c11", "c12", "c22"};
constexpr size_t kNumFloatFields = std::size(kFloatFields);
constexpr size_t kPointStep = 4 * (kNumFloatFields + 1);

int RunExport(const TileFileFlags& f, const GlobalOptions& g) {
  if (f.min_count < 2) return UsageError("tiles export: --min-count must be >= 2 (a covariance needs two points)");
  std::error_code ec;
  if (fs::exists(f.pcd, ec) && !f.overwrite) {
    return UsageError("tiles export: " + f.pcd + " exists (use --overwrite)");
  }
  int code = kExitOk;
  const auto t = LoadTile(f.file, &code);
  if (!t) return code;
  const auto& d = t->decoded;
  const size_t n_layers = d.header.layers.size();
  size_t li = 0;
  if (f.layer < 0) {
    for (size_t i = 1; i < n_layers; ++i)
      if (d.header.layers[i].resolution_m < d.header.layers[li].resolution_m) li = i;
  } else if (static_cast<size_t>(f.layer) >= n_layers) {
    return UsageError("tiles export: --layer " + std::to_string(f.layer) + ": the tile has " +
                      std::to_string(n_layers) + " NDT layers (0 .. " + std::to_string(n_layers - 1) + ")");
  } else {
    li = static_cast<size_t>(f.layer);
  }
  const double res = d.header.layers[li].resolution_m;
  const auto cells = d.tile.SortedCells(li);
  pcl::PCLPointCloud2 cloud;
  for (size_t i = 0; i <= kNumFloatFields; ++i) {
    pcl::PCLPointField pf;
    pf.name = i < kNumFloatFields ? kFloatFields[i] : "count";
    pf.offset = static_cast<uint32_t>(4 * i);
    pf.datatype = i < kNumFloatFields ? pcl::PCLPointField::FLOAT32 : pcl::PCLPointField::UINT32;
    pf.count = 1;
    cloud.fields.push_back(pf);
  }
  cloud.height = 1;
  cloud.point_step = kPointStep;
  cloud.is_bigendian = false;
  cloud.is_dense = true;
  cloud.data.reserve(cells.size() * kPointStep);
  size_t skipped = 0;
  for (const auto& c : cells) {
    if (c.stats.count < f.min_count) {
      ++skipped;
      continue;
    }
    const core::Vec3 centre = (c.key.cast<double>() + core::Vec3::Constant(0.5)) * res;
    const core::Vec3 m = centre + c.stats.Mean();
    const core::Mat3 cov = c.stats.Covariance();
    const float v[kNumFloatFields] = {
        static_cast<float>(m.x()),     static_cast<float>(m.y()),     static_cast<float>(m.z()),
        static_cast<float>(cov(0, 0)), static_cast<float>(cov(0, 1)), static_cast<float>(cov(0, 2)),
        static_cast<float>(cov(1, 1)), static_cast<float>(cov(1, 2)), static_cast<float>(cov(2, 2))};
    const uint32_t n = static_cast<uint32_t>(std::min<uint64_t>(c.stats.count, std::numeric_limits<uint32_t>::max()));
    const size_t at = cloud.data.size();
    cloud.data.resize(at + kPointStep);
    std::memcpy(cloud.data.data() + at, v, sizeof(v));
    std::memcpy(cloud.data.data() + at + sizeof(v), &n, sizeof(n));
  }
  cloud.width = static_cast<uint32_t>(cloud.data.size() / kPointStep);
  cloud.row_step = cloud.point_step * cloud.width;
  // Written beside the target and renamed, so a failed export leaves no partial PCD.
  const std::string tmp = f.pcd + ".tmp";
  int rc = -1;
  try {
    pcl::PCDWriter w;
    rc = w.writeBinary(tmp, cloud);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hdmapctl: UNAVAILABLE: %s: %s\n", f.pcd.c_str(), e.what());
    rc = -1;
  }
  if (rc != 0 || (fs::rename(tmp, f.pcd, ec), ec)) {
    fs::remove(tmp, ec);
    return Fail(Status::Unavailable("tiles export: cannot write " + f.pcd));
  }
  if (g.json) {
    PrintJson({{"file", f.file},
               {"pcd", f.pcd},
               {"profile", codec::ProfileName(d.header.profile)},
               {"layer", li},
               {"resolution", res},
               {"cells", cloud.width},
               {"cells_skipped", skipped}});
  } else {
    std::cout << "wrote " << cloud.width << " cells of layer " << li << " (" << res << " m) to " << f.pcd;
    if (skipped) std::cout << "; " << skipped << " cells with fewer than " << f.min_count << " points skipped";
    std::cout << "\n";
  }
  return kExitOk;
}

}  // namespace

void AddTileFileCommands(CLI::App* tiles, GlobalOptions& g, int* exit_code) {
  auto f = std::make_shared<TileFileFlags>();
  auto* inspect = tiles->add_subcommand("inspect", "print a tile file's header, layers, cell counts and provenance");
  inspect->add_option("FILE", f->file, "tile blob (exact or compact profile)")->required();
  inspect->callback([f, &g, exit_code] { *exit_code = RunInspect(*f, g); });
  auto* exp = tiles->add_subcommand("export", "write an NDT layer's cell means and covariances as a PCD");
  exp->add_option("FILE", f->file, "tile blob (exact or compact profile)")->required();
  exp->add_option("--pcd", f->pcd, "output PCD file")->required();
  exp->add_option("--layer", f->layer, "NDT layer index (default: the finest)")->check(CLI::NonNegativeNumber);
  exp->add_option("--min-count", f->min_count, "skip cells with fewer points (default 2)");
  exp->add_flag("--overwrite", f->overwrite, "replace an existing PCD");
  exp->callback([f, &g, exit_code] { *exit_code = RunExport(*f, g); });
}

}  // namespace hdmap::cli
