#include <gtest/gtest.h>

#include "core/json_reader.h"

namespace tide {
namespace {

struct Params {
    Real radius = 0.01;
    int count = 3;
    bool on = false;
    std::string method = "a";
    Vec3 gravity{0, -9.81, 0};
};

Params read(const Json& doc, Schema* schema = nullptr) {
    JsonReader r(doc, "scene.json", "/sim", schema);
    Params p;
    r.read("radius", p.radius, Range::positive(), "radius [m]");
    r.read("count", p.count, Range::closed(1, 10), "count");
    r.read("on", p.on, "switch");
    r.read_choice("method", p.method, {"a", "b"}, "method");
    r.read("gravity", p.gravity, Range{}, "gravity [m/s^2]");
    r.finish();
    return p;
}

std::string error_of(const Json& doc) {
    try {
        read(doc);
    } catch (const ConfigError& e) {
        return e.what();
    }
    return "";
}

TEST(JsonReader, DefaultsStayWhenKeysAreAbsent) {
    Params p = read(Json::object());
    EXPECT_EQ(p.radius, Real(0.01));
    EXPECT_EQ(p.count, 3);
    EXPECT_EQ(p.method, "a");
}

TEST(JsonReader, ReadsValues) {
    Params p = read(Json::parse(R"({"radius": 0.5, "count": 7, "on": true, "method": "b",
                                    "gravity": [0, 0, -1]})"));
    EXPECT_EQ(p.radius, Real(0.5));
    EXPECT_EQ(p.count, 7);
    EXPECT_TRUE(p.on);
    EXPECT_EQ(p.method, "b");
    EXPECT_EQ(p.gravity, Vec3(0, 0, -1));
}

TEST(JsonReader, UnknownKeyNamesFilePathAndValidKeys) {
    std::string e = error_of(Json::parse(R"({"radiuss": 0.5})"));
    EXPECT_NE(e.find("scene.json"), std::string::npos) << e;
    EXPECT_NE(e.find("/sim/radiuss"), std::string::npos) << e;
    EXPECT_NE(e.find("unknown key"), std::string::npos) << e;
    EXPECT_NE(e.find("radius"), std::string::npos) << e;
    EXPECT_NE(e.find("did you mean \"radius\"?"), std::string::npos) << e;
}

TEST(JsonReader, ClosestNameSuggestsOnlyWhatIsNear) {
    const std::vector<std::string> presets = {"ball_in_tank", "buoyancy", "dam_break", "egg_floor"};
    EXPECT_EQ(closest_name("ball_in_tnk", presets), "ball_in_tank");
    EXPECT_EQ(closest_name("dambreak", presets), "dam_break");
    EXPECT_EQ(closest_name("bouyancy", presets), "buoyancy");  // a swap is one edit
    EXPECT_EQ(closest_name("teapot", presets), "");
    EXPECT_EQ(closest_name("x", presets), "");
    EXPECT_EQ(did_you_mean("egg_flor", presets), "; did you mean \"egg_floor\"?");
}

TEST(JsonReader, WrongTypeNamesPathValueAndExpectation) {
    std::string e = error_of(Json::parse(R"({"radius": "big"})"));
    EXPECT_NE(e.find("/sim/radius"), std::string::npos) << e;
    EXPECT_NE(e.find("\"big\""), std::string::npos) << e;
    EXPECT_NE(e.find("expected a number"), std::string::npos) << e;
    EXPECT_NE(error_of(Json::parse(R"({"count": 2.5})")).find("expected an integer"),
              std::string::npos);
    EXPECT_NE(error_of(Json::parse(R"({"gravity": [1, 2]})")).find("3 numbers"), std::string::npos);
}

TEST(JsonReader, OutOfRangeNamesValueAndRange) {
    std::string e = error_of(Json::parse(R"({"count": 11})"));
    EXPECT_NE(e.find("/sim/count"), std::string::npos) << e;
    EXPECT_NE(e.find("11"), std::string::npos) << e;
    EXPECT_NE(e.find("[1, 10]"), std::string::npos) << e;
    EXPECT_NE(error_of(Json::parse(R"({"radius": 0})")).find("> 0"), std::string::npos);
}

TEST(JsonReader, UnknownChoiceListsValidNames) {
    std::string e = error_of(Json::parse(R"({"method": "c"})"));
    EXPECT_NE(e.find("\"c\""), std::string::npos) << e;
    EXPECT_NE(e.find("a, b"), std::string::npos) << e;
}

TEST(JsonReader, AListOfChoicesNamesTheBadEntryAndTheValidNames) {
    auto read_layers = [](const char* text) {
        const Json doc = Json::parse(text);
        JsonReader r(doc, "s.json");
        std::vector<std::string> layers{"albedo"};
        r.read_choices("aovs", layers, {"albedo", "normal", "depth"}, "layers");
        return layers;
    };
    EXPECT_EQ(read_layers("{}"), std::vector<std::string>{"albedo"});
    EXPECT_EQ(read_layers(R"({"aovs": ["depth", "normal"]})"),
              (std::vector<std::string>{"depth", "normal"}));
    EXPECT_TRUE(read_layers(R"({"aovs": []})").empty());
    auto error = [&](const char* text) {
        try {
            read_layers(text);
        } catch (const ConfigError& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    EXPECT_EQ(error(R"({"aovs": ["albedo", "normals"]})"),
              "s.json: /aovs/1: unknown name \"normals\"; did you mean \"normal\"?; valid: "
              "albedo, normal, depth");
    EXPECT_NE(error(R"({"aovs": ["depth", "depth"]})").find("/aovs/1: \"depth\" is listed twice"),
              std::string::npos);
    EXPECT_NE(error(R"({"aovs": "depth"})").find("/aovs: expected a list"), std::string::npos);
    EXPECT_NE(error(R"({"aovs": [3]})").find("/aovs/0: expected one of"), std::string::npos);
}

TEST(JsonReader, SchemaRecordsDefaultsAndResolvedValues) {
    Schema schema;
    read(Json::parse(R"({"count": 5})"), &schema);
    ASSERT_EQ(schema.params.size(), 5u);
    EXPECT_EQ(schema.params[1].path, "/sim/count");
    EXPECT_EQ(schema.params[1].value, "3");
    Json resolved = resolved_json(schema);
    EXPECT_EQ(resolved["sim"]["count"], 5);
    EXPECT_EQ(resolved["sim"]["method"], "a");
}

TEST(JsonReader, NestedObjectsAndArraysCarryTheirPath) {
    Json doc = Json::parse(R"({"items": [{"x": 1}, {"x": "no"}]})");
    JsonReader r(doc, "f.json");
    auto items = r.objects("items");
    ASSERT_EQ(items.size(), 2u);
    Real x = 0;
    items[0].read("x", x, Range{}, "");
    try {
        items[1].read("x", x, Range{}, "");
        FAIL() << "no error";
    } catch (const ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("/items/1/x"), std::string::npos) << e.what();
    }
}

TEST(ApplyOverride, SetsNestedValuesAndCreatesMissingKeys) {
    Json doc = Json::parse(R"({"render": {"samples": 4}, "list": [{"a": 1}]})");
    apply_override(doc, "render.samples=8");
    apply_override(doc, "render.camera.fov_deg=30");
    apply_override(doc, "list[0].a=2.5");
    apply_override(doc, "simulate.solver=dem_spheres");
    EXPECT_EQ(doc["render"]["samples"], 8);
    EXPECT_EQ(doc["render"]["camera"]["fov_deg"], 30);
    EXPECT_EQ(doc["list"][0]["a"], 2.5);
    EXPECT_EQ(doc["simulate"]["solver"], "dem_spheres");
}

TEST(ApplyOverride, RejectsMalformedAssignments) {
    Json doc = Json::parse(R"({"list": [1]})");
    EXPECT_THROW(apply_override(doc, "novalue"), ConfigError);
    EXPECT_THROW(apply_override(doc, "=3"), ConfigError);
    EXPECT_THROW(apply_override(doc, "list[3]=1"), ConfigError);
    EXPECT_THROW(apply_override(doc, "list[x]=1"), ConfigError);
}

}  // namespace
}  // namespace tide
