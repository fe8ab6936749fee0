#include "hdmap/tools/import/tile_accumulator.hpp"

#include <algorithm>
#include <cmath>

#include "hdmap/core/geometry/ray_traversal.hpp"

namespace hdmap::tools {

TileAccumulator::TileAccumulator(MapDirWriter* writer, size_t max_resident_tiles)
    : writer_(writer), max_resident_(std::max<size_t>(1, max_resident_tiles)), grid_(writer->info().tiles.tile_size) {}

size_t TileAccumulator::total_tiles() const {
  size_t n = writer_->num_tiles();
  for (const auto& [key, e] : resident_) n += writer_->HasTile(key) ? 0 : 1;
  return n;
}

Status TileAccumulator::MakeRoom() {
  while (resident_.size() >= max_resident_) {
    auto victim = resident_.end();
    for (auto it = resident_.begin(); it != resident_.end(); ++it) {
      if (it->second.last_use == tick_) continue;  // in use by the current call
      if (victim == resident_.end() || it->second.last_use < victim->second.last_use) victim = it;
    }
    if (victim == resident_.end()) break;  // everything is in use now: allowed to exceed the bound
    if (victim->second.dirty) {
      HDMAP_RETURN_IF_ERROR(writer_->WriteTile(victim->second.tile));
      ++spills_;
    }
    resident_.erase(victim);
  }
  return Status::Ok();
}

Result<TileAccumulator::Entry*> TileAccumulator::Get(core::TileKey key, bool create) {
  auto it = resident_.find(key);
  if (it == resident_.end()) {
    const bool on_disk = writer_->HasTile(key);
    if (!on_disk && !create) return static_cast<Entry*>(nullptr);
    HDMAP_RETURN_IF_ERROR(MakeRoom());
    if (on_disk) {
      HDMAP_ASSIGN_OR_RETURN(core::Tile t, writer_->ReadTile(key));
      it = resident_.emplace(key, Entry{std::move(t), 0, false}).first;
      ++reloads_;
    } else {
      it = resident_.emplace(key, Entry{core::Tile(key, writer_->info().tiles), 0, true}).first;
    }
    peak_resident_ = std::max(peak_resident_, resident_.size());
  }
  it->second.last_use = tick_;
  return &it->second;
}

Result<size_t> TileAccumulator::Insert(const core::Points& map_points, const std::string& job_id) {
  std::map<core::TileKey, core::Points> split;
  for (const auto& p : map_points) {
    if (p.allFinite()) split[grid_.KeyOf(p)].push_back(p);
  }
  size_t inserted = 0;
  for (auto& [key, pts] : split) {
    ++tick_;  // one tile at a time: only the tile being filled is pinned
    HDMAP_ASSIGN_OR_RETURN(Entry * e, Get(key, true));
    const size_t outside = e->tile.InsertPoints(pts, job_id);
    inserted += pts.size() - outside;
    e->dirty = true;
  }
  return inserted;
}

Result<size_t> TileAccumulator::AddEvidence(const std::vector<core::KeyedEvidence>& cells, bool misses_need_points) {
  const core::TileConfig& tc = writer_->info().tiles;
  const double res = tc.evidence_resolution;
  size_t finest = 0;
  for (size_t l = 1; l < tc.ndt_resolutions.size(); ++l) {
    if (tc.ndt_resolutions[l] < tc.ndt_resolutions[finest]) finest = l;
  }
  const double ndt_res = tc.ndt_resolutions.empty() ? 0.0 : tc.ndt_resolutions[finest];
  std::map<core::TileKey, std::vector<const core::KeyedEvidence*>> split;
  for (const auto& c : cells) split[grid_.KeyOf(core::VoxelCentre(c.key, res))].push_back(&c);
  size_t added = 0;
  for (const auto& [key, list] : split) {
    ++tick_;  // one tile at a time, as Insert
    if (misses_need_points && ndt_res > 0) {
      // A tile that does not exist holds no points: its misses-only cells are dropped unread.
      bool any_hit = false;
      for (const auto* c : list) any_hit = any_hit || c->cell.hits > 0;
      if (!any_hit && !Exists(key)) continue;
    }
    HDMAP_ASSIGN_OR_RETURN(Entry * e, Get(key, true));
    for (const auto* c : list) {
      if (misses_need_points && ndt_res > 0 && c->cell.hits == 0 &&
          !e->tile.FindStats(finest, core::KeyOfPoint(core::VoxelCentre(c->key, res), ndt_res))) {
        continue;
      }
      HDMAP_RETURN_IF_ERROR(e->tile.AddEvidence(c->key, c->cell));
      e->dirty = true;
      ++added;
    }
  }
  return added;
}

Result<std::vector<const core::Tile*>> TileAccumulator::TilesInBox(double min_x, double min_y, double max_x,
                                                                   double max_y) {
  ++tick_;  // every tile of the box is pinned for this call: the pointers stay valid
  std::vector<const core::Tile*> out;
  for (const core::TileKey& key : grid_.KeysInBox(min_x, min_y, max_x, max_y)) {
    HDMAP_ASSIGN_OR_RETURN(Entry * e, Get(key, false));
    if (e) out.push_back(&e->tile);
  }
  return out;
}

Status TileAccumulator::Flush() {
  for (auto& [key, e] : resident_) {
    if (!e.dirty) continue;
    HDMAP_RETURN_IF_ERROR(writer_->WriteTile(e.tile));
    e.dirty = false;
  }
  return Status::Ok();
}

}  // namespace hdmap::tools
