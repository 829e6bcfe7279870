#pragma once
/// Strict reading of JSON scene blocks into plain parameter structs.
///
/// A JsonReader is a view on one JSON object: every key read is marked as used, and finish()
/// rejects whatever is left, so a misspelt key is an error instead of a silently ignored
/// setting. Every error names the file, the JSON path, the value and what was expected.
/// When a Schema is attached, each read also records the parameter (path, type, default,
/// range, doc) so parameter documentation is generated from the code that reads it.
#include <array>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/types.h"

namespace tide {

using Json = nlohmann::json;

/// Closed interval of valid values for a number (or for each component of a vector).
struct Range {
    double lo = -std::numeric_limits<double>::infinity();
    double hi = std::numeric_limits<double>::infinity();
    bool lo_open = false;  ///< true: value must be > lo (not >=)

    static Range positive() { return {0, std::numeric_limits<double>::infinity(), true}; }
    static Range non_negative() { return {0, std::numeric_limits<double>::infinity(), false}; }
    static Range closed(double lo, double hi) { return {lo, hi, false}; }
    static Range at_least(double lo) {
        return {lo, std::numeric_limits<double>::infinity(), false};
    }
    bool contains(double v) const { return (lo_open ? v > lo : v >= lo) && v <= hi; }
    std::string describe() const;
};

/// One documented parameter, as recorded by a Schema.
struct ParamDoc {
    std::string path;   ///< JSON path, e.g. /simulate/particle_radius
    std::string type;   ///< number, integer, boolean, string, vec3, ...
    std::string value;  ///< default (the value before reading), as JSON text
    Json resolved;      ///< the value after reading (the default where the key was absent)
    std::string range;  ///< valid range or choices
    std::string doc;    ///< meaning and unit
};

/// Collects ParamDocs while a scene is read.
struct Schema {
    std::vector<ParamDoc> params;
};

class JsonReader {
  public:
    /// `node` must outlive the reader. `file` and `path` only label errors.
    JsonReader(const Json& node, std::string file, std::string path = "", Schema* schema = nullptr);

    const std::string& file() const { return file_; }
    const std::string& path() const { return path_; }
    const Json& node() const { return node_; }
    bool has(const std::string& key) const { return node_.contains(key); }

    /// Reads an optional key into `value`; absent keys leave the default in place.
    void read(const std::string& key, Real& value, Range range, const std::string& doc);
    void read(const std::string& key, int& value, Range range, const std::string& doc);
    void read(const std::string& key, bool& value, const std::string& doc);
    void read(const std::string& key, std::string& value, const std::string& doc);
    /// `derived_default` documents a default computed from the scene (a centre, a size) in
    /// words: its digits would differ between the float and the double build.
    void read(const std::string& key, Vec3& value, Range range, const std::string& doc,
              const char* derived_default = nullptr);
    void read(const std::string& key, std::array<int, 2>& value, Range range,
              const std::string& doc);
    /// A string that must be one of `choices` (names: solvers, methods, materials, ...).
    void read_choice(const std::string& key, std::string& value,
                     const std::vector<std::string>& choices, const std::string& doc);

    /// A list of distinct strings, each one of `choices` (layers, passes, ...).
    void read_choices(const std::string& key, std::vector<std::string>& values,
                      const std::vector<std::string>& choices, const std::string& doc);

    /// Sub-object; absent keys give an empty object, so its defaults apply.
    JsonReader object(const std::string& key, const std::string& doc = "");
    /// Array of objects; absent gives an empty list.
    std::vector<JsonReader> objects(const std::string& key, const std::string& doc = "");
    /// Marks `key` used without reading it (the block is read elsewhere, e.g. by a stage).
    void skip(const std::string& key);

    /// Throws ConfigError naming the first key that was never read.
    void finish() const;

    /// An error at this reader's path (or at `key` below it).
    [[noreturn]] void fail(const std::string& key, const std::string& message) const;
    std::string key_path(const std::string& key) const;

  private:
    const Json* lookup(const std::string& key);
    void record(const std::string& key, const char* type, const Json& def, const Json& value,
                std::string range, const std::string& doc);
    Real read_number(const std::string& key, const Json& v, Range range, bool integer);

    const Json& node_;
    std::string file_;
    std::string path_;
    Schema* schema_;
    std::shared_ptr<std::set<std::string>> used_;
};

/// The scene as read, every default filled in: each recorded parameter at its JSON path.
Json resolved_json(const Schema& schema);

/// Parses a file (comments allowed) or throws IoError / ConfigError naming it.
Json load_json_file(const std::string& file);

/// Applies `path=value` (path: a.b[2].c, value: JSON text or a bare string) to `doc`.
/// Missing object keys are created (the strict scene reader then rejects unknown ones); an
/// array index must exist. Throws ConfigError for a malformed assignment.
void apply_override(Json& doc, const std::string& assignment);

/// The candidate nearest to a misspelt `name` (fewest single-character edits, a swap of two
/// neighbours counting as one), or "" when none is near enough to be what was meant.
std::string closest_name(const std::string& name, const std::vector<std::string>& candidates);

/// `; did you mean "x"?` for the closest candidate, or "".
std::string did_you_mean(const std::string& name, const std::vector<std::string>& candidates);

}  // namespace tide
