// hdmap-bench layout: how to store NDT cells for lookup. Measures lookups along a real scan
// (the pattern of NDT matching: each transformed point looks up its voxel and the 6 face
// neighbours) for the candidate layouts, side by side in one run.
#include <openvdb/openvdb.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/tools/cloud_io.hpp"

namespace hdmap::bench {
namespace {

struct LayoutOptions {
  std::string data = "../shared/data/real";
  bool json = false;
  int runs = 7;
};

uint64_t Pack(int x, int y, int z) {
  return (uint64_t(uint32_t(x) & 0x1fffff) << 42) | (uint64_t(uint32_t(y) & 0x1fffff) << 21) |
         uint64_t(uint32_t(z) & 0x1fffff);
}

int RunLayout(const LayoutOptions& o) {
  tools::CloudReadOptions ro;
  ro.bin_fields = tools::BinFields::kXyz;
  auto target = tools::ReadCloud(o.data + "/koide3_gtsam_points/kitti_00/000000.bin", ro);
  auto source = tools::ReadCloud(o.data + "/koide3_gtsam_points/kitti_00/000001.bin", ro);
  if (!target.ok() || !source.ok()) {
    std::fprintf(stderr, "hdmap-bench layout: needs ../shared/data/real (KITTI 00 pair)\n");
    return 3;
  }
  const double res = 1.0;
  // Occupied voxels of the target (cells), and the query points (source, 0.5 m voxels).
  std::vector<openvdb::Coord> cells;
  for (const auto& p : core::VoxelDownsample(target->points, res)) {
    cells.emplace_back(int(std::floor(p.x() / res)), int(std::floor(p.y() / res)), int(std::floor(p.z() / res)));
  }
  std::vector<openvdb::Coord> queries;
  for (const auto& p : core::VoxelDownsample(source->points, 0.5)) {
    queries.emplace_back(int(std::floor(p.x() / res)), int(std::floor(p.y() / res)), int(std::floor(p.z() / res)));
  }
  const openvdb::Coord off[7] = {{0, 0, 0}, {1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  const double lookups = double(queries.size()) * 7;

  auto g543 = openvdb::Int32Grid::create(-1);
  using Tree43 = openvdb::tree::Tree3<int32_t, 4, 3>::Type;
  auto g43 = openvdb::Grid<Tree43>::create(-1);
  std::unordered_map<uint64_t, int32_t> hash;
  std::vector<std::pair<uint64_t, int32_t>> sorted;
  {
    auto a = g543->getAccessor();
    auto b = g43->getAccessor();
    for (size_t i = 0; i < cells.size(); ++i) {
      a.setValue(cells[i], int32_t(i));
      b.setValue(cells[i], int32_t(i));
      hash[Pack(cells[i].x(), cells[i].y(), cells[i].z())] = int32_t(i);
      sorted.push_back({Pack(cells[i].x(), cells[i].y(), cells[i].z()), int32_t(i)});
    }
    std::sort(sorted.begin(), sorted.end());
  }
  auto time = [&](auto&& body) {
    std::vector<double> ms;
    int64_t sink = 0;
    for (int r = 0; r < o.runs; ++r) ms.push_back(TimeMs([&] { sink += body(); }));
    if (sink == 42) std::printf(" ");   // keep the work observable
    return Median(ms) * 1e6 / lookups;  // ns per lookup
  };
  const double ns543 = time([&] {
    auto acc = g543->getConstAccessor();
    int64_t s = 0;
    for (const auto& q : queries)
      for (const auto& d : off) s += acc.getValue(q + d);
    return s;
  });
  const double ns43 = time([&] {
    auto acc = g43->getConstAccessor();
    int64_t s = 0;
    for (const auto& q : queries)
      for (const auto& d : off) s += acc.getValue(q + d);
    return s;
  });
  const double ns_hash = time([&] {
    int64_t s = 0;
    for (const auto& q : queries)
      for (const auto& d : off) {
        const auto c = q + d;
        auto it = hash.find(Pack(c.x(), c.y(), c.z()));
        s += it == hash.end() ? -1 : it->second;
      }
    return s;
  });
  const double ns_sorted = time([&] {
    int64_t s = 0;
    for (const auto& q : queries)
      for (const auto& d : off) {
        const auto c = q + d;
        const uint64_t k = Pack(c.x(), c.y(), c.z());
        auto it = std::lower_bound(sorted.begin(), sorted.end(), std::make_pair(k, INT32_MIN));
        s += (it != sorted.end() && it->first == k) ? it->second : -1;
      }
    return s;
  });
  const nlohmann::json j = {{"cells", cells.size()}, {"lookups", lookups},          {"vdb_543_ns", ns543},
                            {"vdb_43_ns", ns43},     {"unordered_map_ns", ns_hash}, {"sorted_vector_ns", ns_sorted}};
  if (o.json) {
    std::cout << j.dump() << std::endl;
  } else {
    std::printf("%zu cells, %.0f lookups (voxel + 6 faces along the KITTI 00 frame 1 scan)\n", cells.size(), lookups);
    std::printf("OpenVDB index grid 5-4-3 (NdtMap):      %6.2f ns/lookup\n", ns543);
    std::printf("OpenVDB index grid 4-3 (tile layers):   %6.2f ns/lookup\n", ns43);
    std::printf("std::unordered_map<uint64, int32>:      %6.2f ns/lookup\n", ns_hash);
    std::printf("sorted vector + binary search:          %6.2f ns/lookup\n", ns_sorted);
  }
  return 0;
}

}  // namespace

void AddLayoutBench(CLI::App& app) {
  auto o = std::make_shared<LayoutOptions>();
  auto* cmd = app.add_subcommand("layout", "cell lookup speed of the candidate voxel layouts");
  cmd->add_option("--data", o->data, "the real-data folder")->capture_default_str();
  cmd->add_flag("--json", o->json, "print one JSON object");
  cmd->add_option("--runs", o->runs)->capture_default_str();
  cmd->callback([o] { g_exit_code = RunLayout(*o); });
}

}  // namespace hdmap::bench
