#include "core/json_reader.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

namespace tide {
namespace {

std::string format_number(double v) {
    std::ostringstream s;
    s << v;
    return s.str();
}

/// A Real as JSON by its shortest decimal form, so a float build records 0.01, not
/// 0.009999999776 (documentation and manifests read the same in both precisions).
Json number_json(Real v) {
    char buf[32];
    auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
    return std::strtod(std::string(buf, end).c_str(), nullptr);
}

Json vec3_json(const Vec3& v) {
    return Json::array({number_json(v.x()), number_json(v.y()), number_json(v.z())});
}

std::string type_name(const Json& v) {
    if (v.is_number_integer() || v.is_number_unsigned()) return "integer";
    return v.type_name();
}

}  // namespace

std::string Range::describe() const {
    bool lo_inf = std::isinf(lo), hi_inf = std::isinf(hi);
    if (lo_inf && hi_inf) return "any number";
    if (hi_inf) return (lo_open ? "> " : ">= ") + format_number(lo);
    if (lo_inf) return "<= " + format_number(hi);
    return (lo_open ? "(" : "[") + format_number(lo) + ", " + format_number(hi) + "]";
}

JsonReader::JsonReader(const Json& node, std::string file, std::string path, Schema* schema)
    : node_(node),
      file_(std::move(file)),
      path_(std::move(path)),
      schema_(schema),
      used_(std::make_shared<std::set<std::string>>()) {
    if (!node_.is_object() && !node_.is_null())
        throw ConfigError(file_ + ": " + (path_.empty() ? "/" : path_) +
                          ": expected an object, got " + type_name(node_) + " " + node_.dump());
}

std::string JsonReader::key_path(const std::string& key) const { return path_ + "/" + key; }

void JsonReader::fail(const std::string& key, const std::string& message) const {
    std::string where = key.empty() ? (path_.empty() ? "/" : path_) : key_path(key);
    throw ConfigError(file_ + ": " + where + ": " + message);
}

const Json* JsonReader::lookup(const std::string& key) {
    used_->insert(key);
    if (!node_.is_object()) return nullptr;
    auto it = node_.find(key);
    return it == node_.end() ? nullptr : &*it;
}

void JsonReader::record(const std::string& key, const char* type, const Json& def,
                        const Json& value, std::string range, const std::string& doc) {
    if (schema_)
        schema_->params.push_back({key_path(key), type, def.dump(), value, std::move(range), doc});
}

Real JsonReader::read_number(const std::string& key, const Json& v, Range range, bool integer) {
    if (!v.is_number() || (integer && !v.is_number_integer()))
        fail(key, "expected " + std::string(integer ? "an integer" : "a number") + ", got " +
                      type_name(v) + " " + v.dump());
    double x = v.get<double>();
    if (!std::isfinite(x)) fail(key, "value " + v.dump() + " is not finite");
    if (!range.contains(x))
        fail(key, "value " + v.dump() + " is out of range; valid: " + range.describe());
    return Real(x);
}

void JsonReader::read(const std::string& key, Real& value, Range range, const std::string& doc) {
    Json def = number_json(value);
    if (const Json* v = lookup(key)) value = read_number(key, *v, range, false);
    record(key, "number", def, number_json(value), range.describe(), doc);
}

void JsonReader::read(const std::string& key, int& value, Range range, const std::string& doc) {
    Json def = value;
    if (const Json* v = lookup(key)) value = int(read_number(key, *v, range, true));
    record(key, "integer", def, value, range.describe(), doc);
}

void JsonReader::read(const std::string& key, bool& value, const std::string& doc) {
    Json def = value;
    if (const Json* v = lookup(key)) {
        if (!v->is_boolean()) fail(key, "expected true or false, got " + v->dump());
        value = v->get<bool>();
    }
    record(key, "boolean", def, value, "true or false", doc);
}

void JsonReader::read(const std::string& key, std::string& value, const std::string& doc) {
    Json def = value;
    if (const Json* v = lookup(key)) {
        if (!v->is_string()) fail(key, "expected a string, got " + type_name(*v) + " " + v->dump());
        value = v->get<std::string>();
    }
    record(key, "string", def, value, "any text", doc);
}

void JsonReader::read(const std::string& key, Vec3& value, Range range, const std::string& doc,
                      const char* derived_default) {
    Json def = derived_default ? Json(derived_default) : vec3_json(value);
    const Json* v = lookup(key);
    if (!v)
        return record(key, "vec3", def, vec3_json(value), "each component " + range.describe(),
                      doc);
    if (!v->is_array() || v->size() != 3)
        fail(key, "expected an array of 3 numbers [x, y, z], got " + v->dump());
    for (int a = 0; a < 3; ++a) {
        const Json& c = (*v)[a];
        if (!c.is_number()) fail(key, "expected an array of 3 numbers [x, y, z], got " + v->dump());
        double x = c.get<double>();
        if (!range.contains(x))
            fail(key, "component " + std::to_string(a) + " of " + v->dump() +
                          " is out of range; valid: " + range.describe());
        value[a] = Real(x);
    }
    record(key, "vec3", def, vec3_json(value), "each component " + range.describe(), doc);
}

void JsonReader::read(const std::string& key, std::array<int, 2>& value, Range range,
                      const std::string& doc) {
    Json def = Json::array({value[0], value[1]});
    const Json* v = lookup(key);
    if (!v) return record(key, "int2", def, def, "each component " + range.describe(), doc);
    if (!v->is_array() || v->size() != 2 || !(*v)[0].is_number_integer() ||
        !(*v)[1].is_number_integer())
        fail(key, "expected an array of 2 integers, got " + v->dump());
    for (int a = 0; a < 2; ++a) {
        int x = (*v)[a].get<int>();
        if (!range.contains(x))
            fail(key, "component " + std::to_string(a) + " of " + v->dump() +
                          " is out of range; valid: " + range.describe());
        value[a] = x;
    }
    record(key, "int2", def, Json::array({value[0], value[1]}),
           "each component " + range.describe(), doc);
}

void JsonReader::read_choice(const std::string& key, std::string& value,
                             const std::vector<std::string>& choices, const std::string& doc) {
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
    Json def = value;
    const Json* v = lookup(key);
    if (!v) return record(key, "choice", def, def, "one of: " + list, doc);
    if (!v->is_string()) fail(key, "expected one of [" + list + "], got " + v->dump());
    std::string s = v->get<std::string>();
    if (std::find(choices.begin(), choices.end(), s) == choices.end())
        fail(key, "unknown name \"" + s + "\"; valid: " + list);
    value = s;
    record(key, "choice", def, value, "one of: " + list, doc);
}

void JsonReader::read_choices(const std::string& key, std::vector<std::string>& values,
                              const std::vector<std::string>& choices, const std::string& doc) {
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
    const Json def = values;
    const Json* v = lookup(key);
    if (!v) return record(key, "list of names", def, def, "any of: " + list, doc);
    if (!v->is_array()) fail(key, "expected a list of [" + list + "], got " + v->dump());
    std::vector<std::string> read;
    for (std::size_t i = 0; i < v->size(); ++i) {
        const std::string at = key + "/" + std::to_string(i);
        if (!(*v)[i].is_string()) fail(at, "expected one of [" + list + "], got " + (*v)[i].dump());
        const std::string s = (*v)[i].get<std::string>();
        if (std::find(choices.begin(), choices.end(), s) == choices.end())
            fail(at, "unknown name \"" + s + "\"" + did_you_mean(s, choices) + "; valid: " + list);
        if (std::find(read.begin(), read.end(), s) != read.end())
            fail(at, "\"" + s + "\" is listed twice");
        read.push_back(s);
    }
    values = read;
    record(key, "list of names", def, Json(values), "any of: " + list, doc);
}

JsonReader JsonReader::object(const std::string& key, const std::string& doc) {
    static const Json kEmpty = Json::object();
    const Json* v = lookup(key);
    if (v && !v->is_object())
        fail(key, "expected an object, got " + type_name(*v) + " " + v->dump());
    return JsonReader(v ? *v : kEmpty, file_, key_path(key), schema_);
}

std::vector<JsonReader> JsonReader::objects(const std::string& key, const std::string& doc) {
    std::vector<JsonReader> out;
    const Json* v = lookup(key);
    if (!v) return out;
    if (!v->is_array()) fail(key, "expected an array of objects, got " + v->dump());
    for (std::size_t i = 0; i < v->size(); ++i) {
        std::string p = key_path(key) + "/" + std::to_string(i);
        if (!(*v)[i].is_object())
            throw ConfigError(file_ + ": " + p + ": expected an object, got " + (*v)[i].dump());
        out.emplace_back((*v)[i], file_, p, schema_);
    }
    return out;
}

void JsonReader::skip(const std::string& key) { used_->insert(key); }

void JsonReader::finish() const {
    if (!node_.is_object()) return;
    for (const auto& [key, value] : node_.items()) {
        if (used_->count(key)) continue;
        std::string known;
        for (const auto& k : *used_) known += (known.empty() ? "" : ", ") + k;
        fail(key, "unknown key \"" + key + "\"" +
                      did_you_mean(key, std::vector<std::string>(used_->begin(), used_->end())) +
                      (known.empty() ? "" : "; valid keys here: " + known));
    }
}

Json resolved_json(const Schema& schema) {
    Json out = Json::object();
    for (const auto& p : schema.params) out[Json::json_pointer(p.path)] = p.resolved;
    return out;
}

Json load_json_file(const std::string& file) {
    std::ifstream in(file);
    if (!in) throw IoError(file + ": cannot open for reading");
    try {
        return Json::parse(in, nullptr, true, /*ignore_comments=*/true);
    } catch (const Json::exception& e) {  // a syntax error, or a number beyond double
        throw ConfigError(file + ": invalid JSON: " + e.what());
    }
}

void apply_override(Json& doc, const std::string& assignment) {
    auto eq = assignment.find('=');
    if (eq == std::string::npos || eq == 0)
        throw ConfigError("--set " + assignment + ": expected path=value, e.g. render.samples=8");
    std::string path = assignment.substr(0, eq), text = assignment.substr(eq + 1);
    Json value;
    try {
        value = Json::parse(text);
    } catch (const Json::parse_error&) {
        value = text;  // a bare word is a string: --set simulate.solver=dem_spheres
    } catch (const Json::exception& e) {
        throw ConfigError("--set " + assignment + ": " + e.what());
    }
    Json* node = &doc;
    std::string where;
    std::size_t pos = 0;
    while (pos < path.size()) {
        std::size_t end = path.find_first_of(".[", pos);
        std::string key = path.substr(pos, end == std::string::npos ? end : end - pos);
        if (key.empty()) throw ConfigError("--set " + assignment + ": empty key in path");
        where += "/" + key;
        if (node->is_null()) *node = Json::object();
        if (!node->is_object())
            throw ConfigError("--set " + assignment + ": " + where + " is not inside an object");
        node = &(*node)[key];
        pos = end == std::string::npos ? path.size() : end;
        while (pos < path.size() && path[pos] == '[') {
            std::size_t close = path.find(']', pos);
            if (close == std::string::npos)
                throw ConfigError("--set " + assignment + ": missing ']'");
            std::string digits = path.substr(pos + 1, close - pos - 1);
            if (digits.empty() || digits.size() > 9 ||
                digits.find_first_not_of("0123456789") != std::string::npos)
                throw ConfigError("--set " + assignment + ": array index \"" + digits +
                                  "\" is not a number");
            std::size_t index = std::stoul(digits);
            where += "/" + std::to_string(index);
            if (!node->is_array() || index >= node->size())
                throw ConfigError(
                    "--set " + assignment + ": " + where + " does not exist (the array has " +
                    std::to_string(node->is_array() ? node->size() : 0) + " entries)");
            node = &(*node)[index];
            pos = close + 1;
        }
        if (pos < path.size() && path[pos] == '.') ++pos;
    }
    *node = value;
}

std::string closest_name(const std::string& name, const std::vector<std::string>& candidates) {
    // Optimal string alignment distance (Levenshtein plus adjacent transpositions).
    auto distance = [](const std::string& a, const std::string& b) {
        std::vector<std::vector<std::size_t>> d(a.size() + 1,
                                                std::vector<std::size_t>(b.size() + 1));
        for (std::size_t i = 0; i <= a.size(); ++i) d[i][0] = i;
        for (std::size_t j = 0; j <= b.size(); ++j) d[0][j] = j;
        for (std::size_t i = 1; i <= a.size(); ++i)
            for (std::size_t j = 1; j <= b.size(); ++j) {
                const std::size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
                d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
                if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1])
                    d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
            }
        return d[a.size()][b.size()];
    };
    std::string best;
    // Near enough: a third of the name's letters, at least two (ball_in_tnk, stifness).
    std::size_t best_distance = std::max<std::size_t>(2, name.size() / 3) + 1;
    for (const auto& c : candidates)
        if (const std::size_t e = distance(name, c); e < best_distance) {
            best = c;
            best_distance = e;
        }
    return best;
}

std::string did_you_mean(const std::string& name, const std::vector<std::string>& candidates) {
    const std::string best = closest_name(name, candidates);
    return best.empty() ? "" : "; did you mean \"" + best + "\"?";
}

}  // namespace tide
