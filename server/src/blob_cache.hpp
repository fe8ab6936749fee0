// BlobCache: an LRU of immutable tile blobs keyed by (map, tile, version, profile), bounded in
// bytes (server.tile_cache_bytes; 0 disables it). Tile versions never change once committed, so
// a cached blob is never stale; GetTile and FetchUpdatedTiles skip the second metadata lookup,
// the file read and the hash check for hot tiles. Thread-safe.
#pragma once

#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

namespace hdmap::server {

class BlobCache {
 public:
  explicit BlobCache(uint64_t capacity_bytes) : capacity_(capacity_bytes) {}

  static std::string Key(const std::string& map_id, int32_t ix, int32_t iy, uint64_t version, int profile) {
    return map_id + '\0' + std::to_string(ix) + ',' + std::to_string(iy) + '@' + std::to_string(version) + '#' +
           std::to_string(profile);
  }

  std::shared_ptr<const std::string> Get(const std::string& key) {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = index_.find(key);
    if (it == index_.end()) {
      ++misses_;
      return nullptr;
    }
    lru_.splice(lru_.begin(), lru_, it->second);
    ++hits_;
    return it->second->blob;
  }

  void Put(const std::string& key, std::shared_ptr<const std::string> blob) {
    if (blob->size() > capacity_ / 4) return;  // never let one blob evict most of the cache
    std::lock_guard<std::mutex> lock(mu_);
    if (index_.count(key)) return;
    lru_.push_front(Entry{key, blob});
    index_.emplace(key, lru_.begin());
    bytes_ += blob->size();
    while (bytes_ > capacity_ && !lru_.empty()) {
      bytes_ -= lru_.back().blob->size();
      index_.erase(lru_.back().key);
      lru_.pop_back();
    }
  }

  uint64_t bytes() const {
    std::lock_guard<std::mutex> lock(mu_);
    return bytes_;
  }
  uint64_t hits() const {
    std::lock_guard<std::mutex> lock(mu_);
    return hits_;
  }
  uint64_t misses() const {
    std::lock_guard<std::mutex> lock(mu_);
    return misses_;
  }

 private:
  struct Entry {
    std::string key;
    std::shared_ptr<const std::string> blob;
  };
  const uint64_t capacity_;
  mutable std::mutex mu_;
  std::list<Entry> lru_;                                               // Guarded by mu_
  std::unordered_map<std::string, std::list<Entry>::iterator> index_;  // Guarded by mu_
  uint64_t bytes_ = 0;                                                 // Guarded by mu_
  uint64_t hits_ = 0;                                                  // Guarded by mu_
  uint64_t misses_ = 0;                                                // Guarded by mu_
};

}  // namespace hdmap::server
