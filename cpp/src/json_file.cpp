#include "dse/json_file.hpp"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <set>
#include <stdexcept>
#include <vector>

namespace dse {

namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw std::invalid_argument(where + ": " + what);
}

// Follows the parser through the document (a frame per open array or object) to refuse
// repeated keys and deep nesting, and to name where in the document either happened.
class Tracker {
 public:
  explicit Tracker(const std::string& where) : where_(where) {}

  bool operator()(int, json::parse_event_t event, json& parsed) {
    switch (event) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        if (frames_.size() >= static_cast<size_t>(kMaxJsonDepth)) {
          fail(where_, "arrays and objects nest deeper than " + std::to_string(kMaxJsonDepth) +
                           " levels (at " + location(frames_.size(), "the top level") + ")");
        }
        frames_.push_back({event == json::parse_event_t::array_start, 0, {}, {}});
        break;
      case json::parse_event_t::key: {
        Frame& top = frames_.back();
        top.key = parsed.get<std::string>();
        if (!top.keys.insert(top.key).second) {
          fail(where_, "duplicate key " + json(top.key).dump() + " in " +
                           location(frames_.size() - 1, "the top-level object") +
                           " (each key may appear once)");
        }
        break;
      }
      case json::parse_event_t::object_end:
      case json::parse_event_t::array_end:
        frames_.pop_back();
        next_element();
        break;
      case json::parse_event_t::value:
        next_element();
        break;
    }
    return true;
  }

 private:
  struct Frame {
    bool array;
    size_t index;
    std::string key;             // objects: the key of the member being read
    std::set<std::string> keys;  // objects: the keys read so far
  };

  void next_element() {
    if (!frames_.empty() && frames_.back().array) ++frames_.back().index;
  }

  // "lanes[1].centerline": the position inside the first `depth` open containers (the middle
  // of a deep one elided: "[0][0][0]...[0][0]"), `top` when that is the document itself.
  std::string location(size_t depth, const char* top) const {
    std::string out;
    for (size_t i = 0; i < depth; ++i) {
      if (depth > 8 && i == 3) {
        out += "...";
        i = depth - 2;
      }
      const Frame& f = frames_[i];
      if (f.array) {
        out += "[" + std::to_string(f.index) + "]";
      } else {
        out += (out.empty() ? "" : ".") + f.key;
      }
    }
    return out.empty() ? top : out;
  }

  const std::string& where_;
  std::vector<Frame> frames_;
};

}  // namespace

std::string read_file_bytes(const std::string& path, const std::string& where_given) {
  namespace fs = std::filesystem;
  const std::string& where = where_given.empty() ? path : where_given;
  std::error_code ec;
  const fs::file_status status = fs::status(path, ec);
  if (ec) fail(where, "cannot read the file: " + ec.message());
  if (fs::is_directory(status)) fail(where, "is a directory, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(where, std::string("cannot read the file: ") + std::strerror(errno));
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) fail(where, "cannot read the file: read error");
  if (bytes.empty()) fail(where, "is empty (0 bytes)");
  return bytes;
}

std::string utf8_error(const std::string& text) {
  const auto* s = reinterpret_cast<const unsigned char*>(text.data());
  const size_t n = text.size();
  for (size_t i = 0; i < n;) {
    const unsigned char c = s[i];
    // Continuation bytes and the range of the lead byte's second byte (no overlong forms, no
    // surrogates, nothing above U+10FFFF: RFC 3629).
    size_t len = 1;
    unsigned char lo = 0x80, hi = 0xBF;
    if (c < 0x80) {
      len = 1;
    } else if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0) lo = 0xA0;
      if (c == 0xED) hi = 0x9F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0) lo = 0x90;
      if (c == 0xF4) hi = 0x8F;
    } else {
      len = 0;
    }
    bool ok = len > 0 && i + len <= n;
    for (size_t k = 1; ok && k < len; ++k) {
      ok = k == 1 ? (s[i + 1] >= lo && s[i + 1] <= hi) : (s[i + k] >= 0x80 && s[i + k] <= 0xBF);
    }
    if (!ok) {
      size_t line = 1, column = 1;
      for (size_t k = 0; k < i; ++k) {
        column = s[k] == '\n' ? 1 : column + 1;
        line += s[k] == '\n';
      }
      static const char* hex = "0123456789abcdef";
      const std::string byte = {'0', 'x', hex[c >> 4], hex[c & 15]};
      return "byte " + byte + " at line " + std::to_string(line) + ", column " +
             std::to_string(column);
    }
    i += len;
  }
  return "";
}

json parse_json_text(const std::string& text, const std::string& where) {
  const std::string bad = utf8_error(text);
  if (!bad.empty()) fail(where, "is not UTF-8 text: " + bad);
  Tracker tracker(where);
  try {
    return json::parse(text, std::ref(tracker));
  } catch (const json::exception& e) {
    fail(where, std::string("malformed JSON: ") + e.what());
  }
}

json read_json_file(const std::string& path, const std::string& where) {
  return parse_json_text(read_file_bytes(path, where), where.empty() ? path : where);
}

}  // namespace dse
