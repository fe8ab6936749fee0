#include "file_util.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace hdmap::tools::internal {
namespace fs = std::filesystem;

Result<std::string> ReadFileBounded(const std::string& path, uint64_t max_bytes) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (ec || !fs::exists(st)) return Status::NotFound("no such file: " + path);
  if (!fs::is_regular_file(st)) return Status::InvalidArgument(path + ": not a regular file");
  const uint64_t size = fs::file_size(path, ec);
  if (ec) return Status::Unavailable("cannot stat " + path + ": " + ec.message());
  if (size > max_bytes) {
    return Status::InvalidArgument(path + ": " + std::to_string(size) + " bytes, above the limit of " +
                                   std::to_string(max_bytes));
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::Unavailable("cannot open " + path);
  std::string bytes(size, '\0');
  in.read(bytes.data(), static_cast<std::streamsize>(size));
  if (static_cast<uint64_t>(in.gcount()) != size) return Status::Unavailable("short read from " + path);
  return bytes;
}

Status WriteFileAtomic(const std::string& path, std::string_view bytes, bool sync) {
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::string name(1, '.');
  name.append(p.filename().string());
  name.append(".tmp-XXXXXX");
  std::string tmpl = (dir / name).string();
  const int fd = mkstemp(tmpl.data());
  if (fd < 0) {
    const int e = errno;
    if (e == ENOENT) return Status::NotFound("cannot write " + path + ": no such directory");
    return Status::Unavailable("cannot create a temporary file for " + path + ": " + std::strerror(e));
  }
  auto fail = [&](const std::string& what, int e) {
    ::close(fd);
    ::unlink(tmpl.c_str());
    if (e == ENOSPC || e == EDQUOT) return Status::ResourceExhausted(what + " " + path + ": " + std::strerror(e));
    return Status::Unavailable(what + " " + path + ": " + std::strerror(e));
  };
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      return fail("cannot write", errno);
    }
    done += static_cast<size_t>(n);
  }
  if (::fchmod(fd, 0644) != 0) return fail("cannot chmod", errno);
  if (sync && ::fsync(fd) != 0) return fail("cannot fsync", errno);
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmpl.c_str());
    return Status::Unavailable("cannot close " + path + ": " + std::strerror(e));
  }
  if (::rename(tmpl.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmpl.c_str());
    return Status::Unavailable("cannot rename into " + path + ": " + std::strerror(e));
  }
  return Status::Ok();
}

Status SyncDirectory(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return Status::Unavailable("cannot open directory " + dir + ": " + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int e = errno;
  ::close(fd);
  if (rc != 0) return Status::Unavailable("cannot fsync directory " + dir + ": " + std::strerror(e));
  return Status::Ok();
}

Status MakeDirectories(const std::string& dir) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return Status::FailedPrecondition(dir + " exists and is not a directory");
    return Status::Ok();
  }
  fs::create_directories(dir, ec);
  if (ec) return Status::Unavailable("cannot create directory " + dir + ": " + ec.message());
  return Status::Ok();
}

bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])), db = std::isdigit(static_cast<unsigned char>(b[j]));
    if (da && db) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare by value: skip leading zeros, then by length, then lexicographically.
      size_t is = i, js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      if (ie - is != je - js) return ie - is < je - js;
      const int c = a.compare(is, ie - is, b, js, je - js);
      if (c != 0) return c < 0;
      if (ie - i != je - j) return ie - i < je - j;  // "01" vs "1": fewer zeros first
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

Result<std::vector<std::string>> ListFiles(const std::string& dir, std::string_view suffix) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return Status::NotFound("no such directory: " + dir);
  std::vector<std::string> names;
  const std::string suf = Lower(std::string(suffix));
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    const std::string name = it->path().filename().string();
    if (name.size() < suf.size() || name[0] == '.') continue;
    if (Lower(name.substr(name.size() - suf.size())) != suf) continue;
    names.push_back(name);
  }
  if (ec) return Status::Unavailable("cannot list " + dir + ": " + ec.message());
  std::sort(names.begin(), names.end(), NaturalLess);
  return names;
}

bool IsDirectory(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec);
}

bool IsRegularFile(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

std::string JoinPath(const std::string& dir, const std::string& name) { return (fs::path(dir) / name).string(); }

std::string Lower(std::string s) {
  for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

Status CheckYamlNesting(std::string_view text, int max_depth, const std::string& what) {
  int depth = 0;
  bool in_double = false, in_single = false, in_comment = false, line_start = true;
  int indent = 0, dashes = 0;
  auto too_deep = [&] {
    return Status::InvalidArgument(what + ": YAML nested too deeply (limit " + std::to_string(max_depth) + ")");
  };
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '\n') {
      in_comment = false;
      in_single = false;  // plain YAML scalars do not span lines here; quotes are per line in hdmap's files
      line_start = true;
      indent = 0;
      dashes = 0;
      continue;
    }
    if (in_comment) continue;
    if (in_double) {
      if (c == '\\')
        ++i;
      else if (c == '"')
        in_double = false;
      continue;
    }
    if (in_single) {
      if (c == '\'') in_single = false;
      continue;
    }
    if (line_start) {
      if (c == ' ') {
        if (++indent > 4 * max_depth) return too_deep();
        continue;
      }
      if (c == '-' && i + 1 < text.size() && (text[i + 1] == ' ' || text[i + 1] == '\n')) {
        if (++dashes > max_depth) return too_deep();
        continue;
      }
      line_start = false;
    }
    if (c == '#')
      in_comment = true;
    else if (c == '"')
      in_double = true;
    else if (c == '\'')
      in_single = true;
    else if (c == '[' || c == '{') {
      if (++depth > max_depth) return too_deep();
    } else if (c == ']' || c == '}') {
      depth = std::max(0, depth - 1);
    }
  }
  return Status::Ok();
}

std::string FormatDouble(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

std::string YamlQuote(std::string_view s) {
  std::string out = "\"";
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += ch;
    } else if (c < 0x20 || c == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", c);
      out += buf;
    } else {
      out += ch;
    }
  }
  return out + "\"";
}

}  // namespace hdmap::tools::internal
