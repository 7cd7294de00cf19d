// The one way the dse core reads a JSON file (scenarios, reward models, --theta, dse-infer's
// cycles): each step refuses a bad file with std::invalid_argument "<where>: <what is wrong>",
// `where` being the file's path or, for text already in memory, the caller's name.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace dse {

/// Deepest nesting of arrays and objects a JSON file may have (a scenario needs 4: lanes[i]
/// .centerline[j][k]). Deeper input is refused before it can exhaust a recursive reader.
inline constexpr int kMaxJsonDepth = 64;

/// The bytes of `path`. Throws "<where>: cannot read the file: <reason>" when it does not exist
/// or cannot be opened, "<where>: is a directory, not a file" and "<where>: is empty (0 bytes)";
/// `where` names the file in these messages (empty: `path`).
std::string read_file_bytes(const std::string& path, const std::string& where = "");

/// Where `text` stops being UTF-8 ("byte 0xff at line 1, column 37"), or "" when it is UTF-8.
std::string utf8_error(const std::string& text);

/// Parses `text`: refuses text that is not UTF-8, nested deeper than kMaxJsonDepth, malformed
/// ("<where>: malformed JSON: ..."), or that repeats a key within an object
/// ("<where>: duplicate key \"id\" in lanes[1] ...").
nlohmann::json parse_json_text(const std::string& text, const std::string& where);

/// read_file_bytes(path, where), then parse_json_text(bytes, where) (`where` empty: `path`).
nlohmann::json read_json_file(const std::string& path, const std::string& where = "");

}  // namespace dse
