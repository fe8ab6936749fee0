// LogWriter / LogReader: round trips over every source, truncation at every byte, a flipped byte
// everywhere, forged lengths (with allocation tracking), chunk-order defects and crash safety.
#include <dirent.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>
#include <sstream>

#include <google/protobuf/util/message_differencer.h>

#include "hdmap/logformat/log_format.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "storage/log_test_util.hpp"
#include "testing/temp_dir.hpp"

// Allocation tracking: the largest single allocation while g_track is set. Replacing the global
// operator new is legal in a program; this test binary is the only user.
namespace {
std::atomic<bool> g_track{false};
std::atomic<size_t> g_max_alloc{0};
void* TrackedAlloc(size_t n) {
  if (g_track.load(std::memory_order_relaxed)) {
    size_t cur = g_max_alloc.load(std::memory_order_relaxed);
    while (n > cur && !g_max_alloc.compare_exchange_weak(cur, n)) {
    }
  }
  void* p = std::malloc(n == 0 ? 1 : n);
  if (!p) throw std::bad_alloc();
  return p;
}
}  // namespace
void* operator new(size_t n) { return TrackedAlloc(n); }
void* operator new[](size_t n) { return TrackedAlloc(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, size_t) noexcept { std::free(p); }
void operator delete[](void* p, size_t) noexcept { std::free(p); }

namespace hdmap::storage {
namespace {

using google::protobuf::util::MessageDifferencer;
using hdmap::testing::ChunkBytes;
using hdmap::testing::ChunkSpan;
using hdmap::testing::EndChunkBytes;
using hdmap::testing::FileHeaderBytes;
using hdmap::testing::MakeFrame;
using hdmap::testing::MakeHeader;
using hdmap::testing::ParseLayout;
using hdmap::testing::ReadFileBytes;
using hdmap::testing::TempDir;
using hdmap::testing::WriteFileBytes;
using hdmap::v1::DriveLogFrame;
using hdmap::v1::DriveLogHeader;

void WriteLog(const std::string& path, const DriveLogHeader& header, const std::vector<DriveLogFrame>& frames,
              const LogWriterConfig& config = {}) {
  auto w = LogWriter::Open(path, config);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  ASSERT_TRUE((*w)->WriteHeader(header).ok());
  for (const auto& f : frames) {
    const Status s = (*w)->WriteFrame(f);
    ASSERT_TRUE(s.ok()) << s.ToString();
  }
  const Status s = (*w)->Close();
  ASSERT_TRUE(s.ok()) << s.ToString();
}

struct ReadOutcome {
  Status status;  // first error (OK if the log ended cleanly)
  bool header_ok = false;
  DriveLogHeader header;
  std::vector<DriveLogFrame> frames;
};

ReadOutcome ReadAll(Result<std::unique_ptr<LogReader>> opened) {
  ReadOutcome out;
  if (!opened.ok()) {
    out.status = opened.status();
    return out;
  }
  LogReader& r = **opened;
  auto h = r.ReadHeader();
  if (!h.ok()) {
    out.status = h.status();
    return out;
  }
  out.header_ok = true;
  out.header = *h;
  for (;;) {
    DriveLogFrame f;
    auto more = r.Next(&f);
    if (!more.ok()) {
      out.status = more.status();
      return out;
    }
    if (!*more) return out;
    out.frames.push_back(std::move(f));
  }
}

// Header + 5 small frames: a log of ~1.5 KB, small enough to cut and corrupt at every byte.
struct SmallLog {
  DriveLogHeader header = MakeHeader();
  std::vector<DriveLogFrame> frames;
  std::string bytes;
  std::vector<ChunkSpan> chunks;
};

SmallLog MakeSmallLog(const std::string& dir) {
  SmallLog log;
  for (uint64_t i = 0; i < 5; ++i) log.frames.push_back(MakeFrame(i, 3 + i));
  const std::string path = dir + "/small.hdlog";
  WriteLog(path, log.header, log.frames);
  log.bytes = ReadFileBytes(path);
  log.chunks = ParseLayout(log.bytes);
  return log;
}

// The chunk a byte offset falls in (chunk k covers [offset_k, end_k)).
size_t ChunkAt(const std::vector<ChunkSpan>& chunks, uint64_t at) {
  for (size_t k = 0; k < chunks.size(); ++k) {
    if (at >= chunks[k].offset && at < chunks[k].end()) return k;
  }
  ADD_FAILURE() << "offset " << at << " is in no chunk";
  return 0;
}

std::string Where(const std::vector<ChunkSpan>& chunks, size_t k) {
  return "chunk " + std::to_string(k) + " at offset " + std::to_string(chunks[k].offset) + ": ";
}

TEST(LogIo, FileLayoutMatchesTheDocumentedFormat) {
  TempDir tmp;
  const SmallLog log = MakeSmallLog(tmp.path());
  ASSERT_EQ(log.chunks.size(), 7u);  // header, 5 frames, end
  EXPECT_EQ(log.bytes.substr(0, 8), "HDMAPLOG");
  EXPECT_EQ(log.chunks[0].offset, 16u);
  EXPECT_EQ(log.chunks[0].type, 1u);
  for (size_t k = 1; k <= 5; ++k) {
    EXPECT_EQ(log.chunks[k].type, 2u);
    DriveLogFrame f;
    ASSERT_TRUE(f.ParseFromString(log.bytes.substr(log.chunks[k].offset + 16, log.chunks[k].length)));
    EXPECT_TRUE(MessageDifferencer::Equals(f, log.frames[k - 1]));
  }
  const ChunkSpan& end = log.chunks.back();
  EXPECT_EQ(end.type, 3u);
  EXPECT_EQ(end.length, 8u);
  EXPECT_EQ(log.bytes.substr(end.offset + 16), hdmap::testing::Le64(5));
  EXPECT_EQ(end.end(), log.bytes.size());
  // The library's encoders agree with the independent ones.
  const auto fh = EncodeFileHeader();
  EXPECT_EQ(std::string(fh.begin(), fh.end()), FileHeaderBytes());
  const std::string end_chunk = EndChunkBytes(5);
  EXPECT_EQ(log.bytes.substr(end.offset), end_chunk);
}

TEST(LogIo, ScanChunksFindsTheSameChunksInAnyPiecesAndNamesDamage) {
  TempDir tmp;
  const SmallLog log = MakeSmallLog(tmp.path());
  for (size_t piece : {1u, 7u, 16u, 33u, 1000u, 1u << 20}) {
    std::string pending;
    uint64_t offset = 0;
    std::vector<std::pair<uint64_t, uint32_t>> seen;  // offset, type
    for (size_t at = 0; at < log.bytes.size(); at += piece) {
      pending += log.bytes.substr(at, piece);
      auto n = ScanChunks(pending, &offset, 1u << 20, [&](const ChunkView& c) {
        seen.emplace_back(c.offset, c.type);
        EXPECT_EQ(std::string(c.payload), log.bytes.substr(c.offset + 16, c.payload.size()));
        return Status::Ok();
      });
      ASSERT_TRUE(n.ok()) << n.status().ToString();
      pending.erase(0, *n);
      EXPECT_EQ(offset + pending.size(), std::min(log.bytes.size(), at + piece));
    }
    EXPECT_TRUE(pending.empty());
    ASSERT_EQ(seen.size(), log.chunks.size()) << piece;
    for (size_t k = 0; k < seen.size(); ++k) {
      EXPECT_EQ(seen[k].first, log.chunks[k].offset);
      EXPECT_EQ(seen[k].second, log.chunks[k].type);
    }
  }
  const auto scan = [](const std::string& bytes, uint64_t max = 1u << 20) {
    uint64_t offset = 0;
    return ScanChunks(bytes, &offset, max, [](const ChunkView&) { return Status::Ok(); }).status();
  };
  EXPECT_EQ(scan("NOTALOG!NOTALOG!").code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(scan(FileHeaderBytes(2)).code(), StatusCode::kUnimplemented);
  std::string flipped = log.bytes;
  flipped[log.chunks[2].offset + 20] ^= 0x10;  // a payload byte of frame 1
  Status s = scan(flipped);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("chunk at offset " + std::to_string(log.chunks[2].offset) + ": crc mismatch (payload)"),
            std::string::npos)
      << s.message();
  flipped = log.bytes;
  flipped[log.chunks[3].offset + 2] ^= 0x10;  // its length
  EXPECT_NE(scan(flipped).message().find("crc mismatch (chunk header)"), std::string::npos);
  s = scan(log.bytes, 4);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("oversized"), std::string::npos) << s.message();
  // What the callback says comes back with the chunk's place.
  uint64_t offset = 0;
  auto n = ScanChunks(log.bytes, &offset, 1u << 20, [](const ChunkView& c) {
    return c.type == 2 ? Status::InvalidArgument("no frames here") : Status::Ok();
  });
  EXPECT_EQ(n.status().message(), "chunk at offset " + std::to_string(log.chunks[1].offset) + ": no frames here");
  EXPECT_EQ(offset, log.chunks[1].offset);
}

TEST(LogIo, RoundTripIsBitIdenticalOverFileStreamAndBytes) {
  TempDir tmp;
  const DriveLogHeader header = MakeHeader();
  std::vector<DriveLogFrame> frames;
  for (uint64_t i = 0; i < 300; ++i) frames.push_back(MakeFrame(i, i % 50 == 7 ? 0 : 20 + (i * 37) % 400));
  frames.push_back(MakeFrame(300, 100000));  // 2.1 MB: larger than the write and read buffers
  for (uint64_t i = 301; i < 321; ++i) frames.push_back(MakeFrame(i, 20000));  // 0.4 MB each
  frames.push_back(MakeFrame(321, 5));
  const std::string path = tmp.path() + "/drive.hdlog";
  {
    auto w = LogWriter::Open(path);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
    ASSERT_TRUE((*w)->WriteHeader(header).ok());
    for (const auto& f : frames) ASSERT_TRUE((*w)->WriteFrame(f).ok());
    EXPECT_EQ((*w)->frames_written(), frames.size());
    ASSERT_TRUE((*w)->Close().ok());
    EXPECT_EQ((*w)->bytes_written(), std::filesystem::file_size(path));
  }
  const std::string bytes = ReadFileBytes(path);
  std::istringstream stream(bytes);
  std::ifstream file_stream(path, std::ios::binary);
  LogReaderConfig tiny;
  tiny.read_buffer_bytes = 64;  // exercises buffer refills across chunk boundaries

  struct Case {
    const char* name;
    Result<std::unique_ptr<LogReader>> reader;
  };
  std::vector<Case> cases;
  cases.push_back({"file", LogReader::Open(path)});
  cases.push_back({"file, 64-byte buffer", LogReader::Open(path, tiny)});
  cases.push_back({"istringstream", LogReader::FromStream(&stream)});
  cases.push_back({"ifstream", LogReader::FromStream(&file_stream)});
  cases.push_back({"bytes", LogReader::FromBytes(bytes)});
  for (auto& c : cases) {
    SCOPED_TRACE(c.name);
    ASSERT_TRUE(c.reader.ok()) << c.reader.status().ToString();
    LogReader& r = **c.reader;
    auto h = r.ReadHeader();
    ASSERT_TRUE(h.ok()) << h.status().ToString();
    EXPECT_EQ(h->SerializeAsString(), header.SerializeAsString());
    DriveLogFrame f;
    for (const auto& expected : frames) {
      auto more = r.Next(&f);
      ASSERT_TRUE(more.ok()) << more.status().ToString();
      ASSERT_TRUE(*more);
      ASSERT_TRUE(MessageDifferencer::Equals(f, expected)) << "frame " << expected.index();
      ASSERT_EQ(f.SerializeAsString(), expected.SerializeAsString());
    }
    auto end = r.Next(&f);
    ASSERT_TRUE(end.ok()) << end.status().ToString();
    EXPECT_FALSE(*end);
    auto again = r.Next(&f);  // stays at the end
    ASSERT_TRUE(again.ok());
    EXPECT_FALSE(*again);
    EXPECT_EQ(r.frames_read(), frames.size());
    EXPECT_EQ(r.offset(), bytes.size());
    EXPECT_EQ(r.chunk_index(), frames.size() + 2);
    // Streaming: the chunk buffer holds one chunk, never the log.
    EXPECT_LE(r.chunk_buffer_bytes(), frames[300].ByteSizeLong());
    EXPECT_LT(r.chunk_buffer_bytes(), bytes.size() / 2);
  }
}

TEST(LogIo, SmallBuffersAndEmptyLogRoundTrip) {
  TempDir tmp;
  LogWriterConfig wc;
  wc.buffer_bytes = 4096;
  std::vector<DriveLogFrame> frames;
  for (uint64_t i = 0; i < 40; ++i) frames.push_back(MakeFrame(i, i * 20));  // 0 .. 12 KB frames
  WriteLog(tmp.path() + "/a.hdlog", MakeHeader(), frames, wc);
  ReadOutcome a = ReadAll(LogReader::Open(tmp.path() + "/a.hdlog"));
  ASSERT_TRUE(a.status.ok()) << a.status.ToString();
  ASSERT_EQ(a.frames.size(), frames.size());
  for (size_t i = 0; i < frames.size(); ++i) EXPECT_EQ(a.frames[i].SerializeAsString(), frames[i].SerializeAsString());

  WriteLog(tmp.path() + "/empty.hdlog", MakeHeader(), {});  // a header and no frame is a valid log
  ReadOutcome e = ReadAll(LogReader::Open(tmp.path() + "/empty.hdlog"));
  ASSERT_TRUE(e.status.ok()) << e.status.ToString();
  EXPECT_TRUE(e.header_ok);
  EXPECT_TRUE(e.frames.empty());
  EXPECT_EQ(std::filesystem::file_size(tmp.path() + "/empty.hdlog"), 16 + 16 + MakeHeader().ByteSizeLong() + 16 + 8);
}

// Every strict prefix of a log is reported as DATA_LOSS naming the chunk it cuts (a cut exactly
// between two chunks names the next one: the end chunk is missing), with every frame before it
// returned intact. Over all three sources.
TEST(LogIo, TruncationAtEveryByteIsDataLossNamingTheChunk) {
  TempDir tmp;
  const SmallLog log = MakeSmallLog(tmp.path());
  // The file is cut shorter and shorter in place (rewriting it from scratch each time would make
  // ext4 flush it on every close).
  const std::string cut_path = tmp.path() + "/cut.hdlog";
  WriteFileBytes(cut_path, log.bytes);
  for (size_t len = log.bytes.size(); len-- > 0;) {
    SCOPED_TRACE("prefix of " + std::to_string(len) + " bytes");
    const std::string prefix = log.bytes.substr(0, len);
    std::filesystem::resize_file(cut_path, len);
    std::istringstream stream(prefix);
    ReadOutcome outcomes[] = {ReadAll(LogReader::Open(cut_path)), ReadAll(LogReader::FromStream(&stream)),
                              ReadAll(LogReader::FromBytes(prefix))};
    for (const ReadOutcome& o : outcomes) {
      ASSERT_EQ(o.status.code(), StatusCode::kDataLoss) << o.status.ToString();
      if (len < 16) {
        EXPECT_NE(o.status.message().find("file header at offset 0: truncated"), std::string::npos)
            << o.status.message();
        continue;
      }
      const size_t k = ChunkAt(log.chunks, len);
      EXPECT_NE(o.status.message().find(Where(log.chunks, k) + "truncated"), std::string::npos) << o.status.message();
      // Chunks before the cut were delivered, bit-identical.
      EXPECT_EQ(o.header_ok, k > 0);
      ASSERT_EQ(o.frames.size(), k > 0 ? k - 1 : 0);
      for (size_t i = 0; i < o.frames.size(); ++i) {
        EXPECT_EQ(o.frames[i].SerializeAsString(), log.frames[i].SerializeAsString());
      }
    }
  }
  // The complete log is fine.
  EXPECT_TRUE(ReadAll(LogReader::FromBytes(log.bytes)).status.ok());
}

// Changing any single byte is detected (CRC-32 catches every error burst of up to 32 bits):
// INVALID_ARGUMENT in the magic, DATA_LOSS naming the chunk and which CRC failed elsewhere.
TEST(LogIo, FlippedByteAnywhereIsACrcErrorNamingTheChunk) {
  TempDir tmp;
  const SmallLog log = MakeSmallLog(tmp.path());
  for (unsigned char mask : {0x01, 0x80, 0xff}) {
    for (size_t at = 0; at < log.bytes.size(); ++at) {
      SCOPED_TRACE("byte " + std::to_string(at) + " ^ " + std::to_string(mask));
      std::string bad = log.bytes;
      bad[at] = static_cast<char>(bad[at] ^ mask);
      const ReadOutcome o = ReadAll(LogReader::FromBytes(bad));
      ASSERT_FALSE(o.status.ok());
      if (at < 8) {
        EXPECT_EQ(o.status.code(), StatusCode::kInvalidArgument) << o.status.ToString();
        EXPECT_NE(o.status.message().find("bad magic"), std::string::npos);
        continue;
      }
      ASSERT_EQ(o.status.code(), StatusCode::kDataLoss) << o.status.ToString();
      if (at < 16) {
        EXPECT_NE(o.status.message().find("file header at offset 0: crc mismatch"), std::string::npos)
            << o.status.message();
        continue;
      }
      const size_t k = ChunkAt(log.chunks, at);
      const bool in_header = at < log.chunks[k].offset + 16;
      EXPECT_NE(o.status.message().find(Where(log.chunks, k) + "crc mismatch (" +
                                        (in_header ? "chunk header" : "payload") + ")"),
                std::string::npos)
          << o.status.message();
      EXPECT_EQ(o.frames.size(), k > 0 ? k - 1 : 0);
    }
  }
}

TEST(LogIo, OversizedLengthIsRejectedWithoutAllocatingIt) {
  const std::string prefix = FileHeaderBytes() + ChunkBytes(1, MakeHeader().SerializeAsString());
  const uint64_t frame_at = prefix.size();
  // A forged, CRC-valid chunk header claiming a 4 GiB - 16 payload, followed by a few bytes.
  const std::string forged = prefix + ChunkBytes(2, "abc", 0xFFFFFFF0u);
  auto reader = LogReader::FromBytes(forged);
  ASSERT_TRUE(reader.ok());
  ASSERT_TRUE((*reader)->ReadHeader().ok());
  DriveLogFrame f;
  g_max_alloc = 0;
  g_track = true;
  auto r = (*reader)->Next(&f);
  g_track = false;
  ASSERT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("chunk 1 at offset " + std::to_string(frame_at) +
                                      ": oversized (payload length 4294967280 above max_chunk_bytes 67108864)"),
            std::string::npos)
      << r.status().message();
  EXPECT_LT(g_max_alloc.load(), size_t{64} << 10) << "largest allocation while rejecting";
  // Sticky: the same error again.
  EXPECT_EQ((*reader)->Next(&f).status().message(), r.status().message());

  // Below the limit but not backed by data: truncated, and the buffer grew only by one step
  // (4 MiB), not to the declared 60 MiB.
  const std::string unbacked = prefix + ChunkBytes(2, std::string(100, 'x'), 60u << 20);
  auto reader2 = LogReader::FromBytes(unbacked);
  ASSERT_TRUE(reader2.ok());
  ASSERT_TRUE((*reader2)->ReadHeader().ok());
  g_max_alloc = 0;
  g_track = true;
  auto r2 = (*reader2)->Next(&f);
  g_track = false;
  ASSERT_EQ(r2.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r2.status().message().find(": truncated (payload has 100 of 62914560 bytes)"), std::string::npos)
      << r2.status().message();
  EXPECT_LE(g_max_alloc.load(), size_t{4} << 20);
  EXPECT_LE((*reader2)->chunk_buffer_bytes(), size_t{4} << 20);

  // A configured limit applies to real frames too.
  LogReaderConfig small;
  small.max_chunk_bytes = 1000;
  const std::string real = prefix + ChunkBytes(2, MakeFrame(0, 200).SerializeAsString()) + EndChunkBytes(1);
  const ReadOutcome o = ReadAll(LogReader::FromBytes(real, small));
  ASSERT_EQ(o.status.code(), StatusCode::kDataLoss);
  EXPECT_NE(o.status.message().find("chunk 1 at offset " + std::to_string(frame_at) + ": oversized"),
            std::string::npos);
}

TEST(LogIo, ChunkSequenceDefectsAreDataLoss) {
  const std::string fh = FileHeaderBytes();
  const std::string header = ChunkBytes(1, MakeHeader().SerializeAsString());
  const std::string frame = ChunkBytes(2, MakeFrame(0, 4).SerializeAsString());
  auto expect = [](const std::string& bytes, StatusCode code, const std::string& text) {
    const ReadOutcome o = ReadAll(LogReader::FromBytes(bytes));
    EXPECT_EQ(o.status.code(), code) << o.status.ToString();
    EXPECT_NE(o.status.message().find(text), std::string::npos) << o.status.message();
  };
  const std::string o1 = "chunk 1 at offset " + std::to_string(fh.size() + header.size()) + ": ";
  const std::string o2 = "chunk 2 at offset " + std::to_string(fh.size() + header.size() + frame.size()) + ": ";
  expect(fh + frame + EndChunkBytes(1), StatusCode::kDataLoss, "chunk 0 at offset 16: unexpected chunk type 2");
  expect(fh + header + header + EndChunkBytes(0), StatusCode::kDataLoss, o1 + "unexpected second header chunk");
  expect(fh + header + ChunkBytes(7, "x") + EndChunkBytes(0), StatusCode::kDataLoss, o1 + "unknown chunk type 7");
  expect(fh + header + frame + EndChunkBytes(2), StatusCode::kDataLoss,
         o2 + "end chunk counts 2 frames, the log has 1");
  expect(fh + header + frame + ChunkBytes(3, "1234"), StatusCode::kDataLoss, o2 + "end chunk payload has 4 bytes");
  expect(fh + header + frame + EndChunkBytes(1) + "z", StatusCode::kDataLoss,
         "chunk 3 at offset " + std::to_string(fh.size() + header.size() + frame.size() + 24) +
             ": trailing data after the end-of-log chunk");
  expect(fh + header + ChunkBytes(2, std::string("\xff\xff\xff\xff\xff", 5)) + EndChunkBytes(1), StatusCode::kDataLoss,
         o1 + "unparsable DriveLogFrame");
  expect(fh + ChunkBytes(1, std::string("\x0a\x7f", 2)) + EndChunkBytes(0), StatusCode::kDataLoss,
         "chunk 0 at offset 16: unparsable DriveLogHeader");
  expect(fh + header + ChunkBytes(2, "abc", 3, /*good_payload_crc=*/false), StatusCode::kDataLoss,
         o1 + "crc mismatch (payload)");
  expect(FileHeaderBytes(2) + header + EndChunkBytes(0), StatusCode::kUnimplemented,
         "unsupported log format version 2");
  expect("PK\x03\x04 this is a zip file", StatusCode::kInvalidArgument, "bad magic (not an hdmap drive log)");
  expect("", StatusCode::kDataLoss, "file header at offset 0: truncated (0 of 16 bytes)");

  // An optional chunk (type bit 31 set) of unknown type is verified and skipped.
  const ReadOutcome ok =
      ReadAll(LogReader::FromBytes(fh + header + ChunkBytes(0x80000005u, "future index") + frame + EndChunkBytes(1)));
  ASSERT_TRUE(ok.status.ok()) << ok.status.ToString();
  ASSERT_EQ(ok.frames.size(), 1u);
  EXPECT_EQ(ok.frames[0].SerializeAsString(), MakeFrame(0, 4).SerializeAsString());
  // ... but its CRC still counts.
  expect(fh + header + ChunkBytes(0x80000005u, "future index", 12, false) + frame + EndChunkBytes(1),
         StatusCode::kDataLoss, o1 + "crc mismatch (payload)");
}

TEST(LogIo, ReaderApiMisuseAndOpenErrors) {
  TempDir tmp;
  EXPECT_EQ(LogReader::Open(tmp.path() + "/missing.hdlog").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(LogReader::Open(tmp.path()).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(LogReader::FromStream(nullptr).status().code(), StatusCode::kInvalidArgument);
  LogReaderConfig bad;
  bad.max_chunk_bytes = uint64_t{1} << 32;
  EXPECT_EQ(LogReader::FromBytes("", bad).status().code(), StatusCode::kInvalidArgument);

  const SmallLog log = MakeSmallLog(tmp.path());
  auto r = LogReader::FromBytes(log.bytes);
  ASSERT_TRUE(r.ok());
  DriveLogFrame f;
  EXPECT_EQ((*r)->Next(&f).status().code(), StatusCode::kFailedPrecondition);
  ASSERT_TRUE((*r)->ReadHeader().ok());
  EXPECT_EQ((*r)->ReadHeader().status().code(), StatusCode::kFailedPrecondition);
  auto more = (*r)->Next(&f);
  ASSERT_TRUE(more.ok() && *more);
  EXPECT_EQ(f.SerializeAsString(), log.frames[0].SerializeAsString());
}

std::vector<std::string> ListDir(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(LogWriter, FinalNameAppearsOnlyAtClose) {
  TempDir tmp;
  const std::string path = tmp.path() + "/drive.hdlog";
  auto w = LogWriter::Open(path);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  const std::string temp = (*w)->temp_path();
  EXPECT_EQ(std::filesystem::path(temp).parent_path(), std::filesystem::path(tmp.path()));
  EXPECT_EQ(std::filesystem::path(temp).filename().string().rfind(".drive.hdlog.tmp-", 0), 0u) << temp;
  ASSERT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
  for (uint64_t i = 0; i < 20; ++i) ASSERT_TRUE((*w)->WriteFrame(MakeFrame(i, 20000)).ok());  // ~6 MB, flushed
  EXPECT_FALSE(std::filesystem::exists(path));
  ASSERT_TRUE(std::filesystem::exists(temp));
  EXPECT_GT(std::filesystem::file_size(temp), 5u << 20);
  // The data on disk so far is a (truncated) log: readable up to the cut, never accepted whole.
  const ReadOutcome partial = ReadAll(LogReader::Open(temp));
  EXPECT_EQ(partial.status.code(), StatusCode::kDataLoss);
  EXPECT_GT(partial.frames.size(), 0u);
  ASSERT_TRUE((*w)->Close().ok());
  EXPECT_TRUE(std::filesystem::exists(path));
  EXPECT_FALSE(std::filesystem::exists(temp));
  EXPECT_EQ(ListDir(tmp.path()), std::vector<std::string>{"drive.hdlog"});
  EXPECT_EQ(std::filesystem::status(path).permissions() & std::filesystem::perms::all, std::filesystem::perms(0644));
  const ReadOutcome full = ReadAll(LogReader::Open(path));
  ASSERT_TRUE(full.status.ok()) << full.status.ToString();
  EXPECT_EQ(full.frames.size(), 20u);
  EXPECT_EQ((*w)->Close().code(), StatusCode::kFailedPrecondition);
}

// A process killed mid-log (SIGKILL: no destructor, no flush) leaves only its temporary file.
TEST(LogWriter, CrashBeforeCloseNeverLeavesALogUnderTheFinalName) {
  TempDir tmp;
  const std::string path = tmp.path() + "/crash.hdlog";
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    auto w = LogWriter::Open(path);
    if (!w.ok() || !(*w)->WriteHeader(MakeHeader()).ok()) _exit(2);
    for (uint64_t i = 0; i < 10; ++i) {
      if (!(*w)->WriteFrame(MakeFrame(i, 30000)).ok()) _exit(3);
    }
    raise(SIGKILL);
    _exit(4);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "child status " << status;
  EXPECT_FALSE(std::filesystem::exists(path));
  const std::vector<std::string> left = ListDir(tmp.path());
  ASSERT_EQ(left.size(), 1u);
  EXPECT_EQ(left[0].rfind(".crash.hdlog.tmp-", 0), 0u) << left[0];
  const ReadOutcome o = ReadAll(LogReader::Open(tmp.path() + "/" + left[0]));
  EXPECT_EQ(o.status.code(), StatusCode::kDataLoss) << o.status.ToString();
  EXPECT_NE(o.status.message().find("truncated"), std::string::npos) << o.status.message();
}

TEST(LogWriter, AbandonedOrFailedLogsLeaveNothing) {
  TempDir tmp;
  const std::string path = tmp.path() + "/x.hdlog";
  {
    auto w = LogWriter::Open(path);
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
    ASSERT_TRUE((*w)->WriteFrame(MakeFrame(0, 10)).ok());
  }  // destroyed without Close
  EXPECT_TRUE(ListDir(tmp.path()).empty());
  {
    auto w = LogWriter::Open(path);
    ASSERT_TRUE(w.ok());
    EXPECT_EQ((*w)->WriteFrame(MakeFrame(0, 10)).code(), StatusCode::kFailedPrecondition);
    EXPECT_EQ((*w)->Close().code(), StatusCode::kFailedPrecondition);  // no header: nothing to publish
    EXPECT_EQ((*w)->WriteHeader(MakeHeader()).code(), StatusCode::kFailedPrecondition);
  }
  EXPECT_TRUE(ListDir(tmp.path()).empty());
  {
    auto w = LogWriter::Open(path);
    ASSERT_TRUE(w.ok());
    ASSERT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
    EXPECT_EQ((*w)->WriteHeader(MakeHeader()).code(), StatusCode::kFailedPrecondition);
    (*w)->Abandon();
    EXPECT_EQ((*w)->WriteFrame(MakeFrame(0, 10)).code(), StatusCode::kFailedPrecondition);
    EXPECT_EQ((*w)->Close().code(), StatusCode::kFailedPrecondition);
  }
  EXPECT_TRUE(ListDir(tmp.path()).empty());
}

TEST(LogWriter, OversizedFrameIsRefusedAndTheWriterStaysUsable) {
  TempDir tmp;
  const std::string path = tmp.path() + "/x.hdlog";
  LogWriterConfig c;
  c.max_chunk_bytes = 4096;
  auto w = LogWriter::Open(path, c);
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
  const Status big = (*w)->WriteFrame(MakeFrame(0, 1000));
  EXPECT_EQ(big.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(big.message().find("above max_chunk_bytes 4096"), std::string::npos) << big.message();
  ASSERT_TRUE((*w)->WriteFrame(MakeFrame(0, 10)).ok());
  ASSERT_TRUE((*w)->Close().ok());
  const ReadOutcome o = ReadAll(LogReader::Open(path));
  ASSERT_TRUE(o.status.ok()) << o.status.ToString();
  EXPECT_EQ(o.frames.size(), 1u);
}

TEST(LogWriter, ExistingFilesAreNotReplacedUnlessAsked) {
  TempDir tmp;
  const std::string path = tmp.path() + "/x.hdlog";
  EXPECT_EQ(LogWriter::Open(tmp.path() + "/no/such/dir/x.hdlog").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(LogWriter::Open(tmp.path() + "/").status().code(), StatusCode::kInvalidArgument);
  WriteFileBytes(path, "precious");
  EXPECT_EQ(LogWriter::Open(path).status().code(), StatusCode::kAlreadyExists);

  // A file that appears under the final name while the log is written is not replaced either.
  const std::string racy = tmp.path() + "/racy.hdlog";
  auto w = LogWriter::Open(racy);
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->WriteHeader(MakeHeader()).ok());
  WriteFileBytes(racy, "other writer");
  EXPECT_EQ((*w)->Close().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(ReadFileBytes(racy), "other writer");
  EXPECT_EQ(ListDir(tmp.path()), (std::vector<std::string>{"racy.hdlog", "x.hdlog"}));

  LogWriterConfig c;
  c.overwrite = true;
  WriteLog(path, MakeHeader(), {MakeFrame(0, 8)}, c);
  const ReadOutcome o = ReadAll(LogReader::Open(path));
  ASSERT_TRUE(o.status.ok()) << o.status.ToString();
  EXPECT_EQ(o.frames.size(), 1u);
}

}  // namespace
}  // namespace hdmap::storage
