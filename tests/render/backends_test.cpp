#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "render/render.h"

namespace tide::render {
namespace {

TEST(Backends, UnknownNameThrowsConfigErrorListingValidNames) {
    try {
        make_backend("no-such-backend");
        FAIL() << "make_backend accepted an unknown name";
    } catch (const ConfigError& e) {
        EXPECT_THAT(e.what(), testing::HasSubstr("'no-such-backend'"));
        for (const std::string& name : backend_names())
            EXPECT_THAT(e.what(), testing::HasSubstr("'" + name + "'"));
    }
}

TEST(Backends, EveryListedNameCanBeCreated) {
    for (const std::string& name : backend_names()) EXPECT_NE(make_backend(name), nullptr) << name;
}

}  // namespace
}  // namespace tide::render
