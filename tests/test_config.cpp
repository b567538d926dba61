// Bad input is rejected before the run starts, with a message naming the key and the file.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <string>
#include <vector>

#include <toml++/toml.h>

#include "engine/errors.hpp"
#include "io/config.hpp"

using namespace granaria;

namespace {

const char* kBase = R"(
[run]
dimension = 2
steps = 10
[time]
dt = 1e-8
[domain]
lo = [-0.01, -0.01]
hi = [0.01, 0.01]
[[materials]]
name = "glass"
density = 2500.0
youngs_modulus = 7e10
poisson_ratio = 0.25
friction = 0.3
[[walls]]
type = "plane"
point = [0.0, -0.005]
normal = [0.0, 1.0]
material = "glass"
[[particles.explicit]]
position = [0.0, 0.0]
radius = 5e-4
material = "glass"
[[particles.explicit]]
position = [0.002, 0.0]
radius = 5e-4
material = "glass"
)";

// Expects rejection with a message containing every fragment.
void expect_rejected(const std::vector<std::string>& sets, const std::vector<std::string>& frags,
                     const std::string& text = kBase) {
  try {
    (void)io::load_config_text(text, "test.toml", sets);
    FAIL() << "accepted a bad config";
  } catch (const InputError& e) {
    const std::string m = e.what();
    for (const auto& f : frags) EXPECT_NE(m.find(f), std::string::npos) << "message: " << m;
    EXPECT_NE(m.find("test.toml"), std::string::npos) << "message does not name the file: " << m;
  }
}

}  // namespace

TEST(Config, BaseConfigIsAcceptedAndResolvedWithDefaults) {
  const auto rc = io::load_config_text(kBase, "test.toml");
  EXPECT_EQ(rc.scene.particles.size(), 2u);
  EXPECT_EQ(rc.name, "test");
  EXPECT_NE(rc.resolved_toml.find("progress_interval_s"), std::string::npos);
  EXPECT_NE(rc.resolved_toml.find("tangential"), std::string::npos);
  // The resolved config is itself a valid config giving the same scene.
  const auto again = io::load_config_text(rc.resolved_toml, "resolved.toml");
  EXPECT_EQ(again.scene.dt, rc.scene.dt);
  EXPECT_EQ(again.resolved_toml, rc.resolved_toml);
}

TEST(Config, UnknownKeyIsRejectedWithItsPath) {
  expect_rejected({"time.dtt=1e-8"}, {"unknown key", "time.dtt"});
  expect_rejected({"materials.0.youngs=1.0"}, {"unknown key", "materials[0].youngs"});
}

TEST(Config, WrongTypeIsRejected) {
  expect_rejected({"run.steps=\"ten\""}, {"run.steps", "integer"});
  expect_rejected({"materials.0.density=\"heavy\""}, {"materials[0].density", "number"});
}

TEST(Config, MissingRequiredKeyIsRejected) {
  std::string t = kBase;
  t.erase(t.find("friction = 0.3"), std::string("friction = 0.3").size());
  expect_rejected({}, {"materials[0].friction", "required"}, t);
}

TEST(Config, NonPositiveYoungsModulusIsRejected) {
  expect_rejected({"materials.0.youngs_modulus=0.0"}, {"materials[0].youngs_modulus", "> 0"});
  expect_rejected({"materials.0.youngs_modulus=-7e10"}, {"materials[0].youngs_modulus"});
}

TEST(Config, PoissonRatioOutsideRangeIsRejected) {
  expect_rejected({"materials.0.poisson_ratio=0.5"}, {"materials[0].poisson_ratio"});
  expect_rejected({"materials.0.poisson_ratio=-1.0"}, {"materials[0].poisson_ratio"});
}

TEST(Config, NonPositiveDensityIsRejected) {
  expect_rejected({"materials.0.density=0.0"}, {"materials[0].density", "> 0"});
}

TEST(Config, NonPositiveRadiusIsRejected) {
  expect_rejected({"particles.explicit.1.radius=0.0"}, {"particles.explicit[1].radius", "> 0"});
}

TEST(Config, NegativeFrictionIsRejected) {
  expect_rejected({"materials.0.friction=-0.1"}, {"materials[0].friction", ">= 0"});
}

TEST(Config, NonPositiveTimeStepIsRejected) {
  expect_rejected({"time.dt=0.0"}, {"time.dt", "> 0"});
  expect_rejected({"time.dt=-1e-8"}, {"time.dt"});
}

TEST(Config, TimeStepAboveRayleighNeedsExplicitOverride) {
  // Rayleigh step of glass (E 7e10, nu 0.25, rho 2500), R = 0.5 mm: about 5.1e-7 s.
  expect_rejected({"time.dt=1e-6"}, {"time.dt", "Rayleigh", "allow_above_rayleigh"});
  const auto rc = io::load_config_text(kBase, "test.toml", {"time.dt=1e-6", "time.allow_above_rayleigh=true"});
  EXPECT_GT(rc.dt_fraction, 1.0);
  // A fraction given directly is checked the same way.
  expect_rejected({"time.dt_fraction=1.5"}, {"time.dt"}, std::string(kBase).replace(std::string(kBase).find("dt = 1e-8"), 9, "dt_fraction = 0.5"));
}

TEST(Config, ParticleOutsideDomainIsRejected) {
  expect_rejected({"particles.explicit.0.position=[0.5, 0.0]"}, {"particles", "particle 0", "outside the domain"});
}

TEST(Config, InitialOverlapBeyondToleranceIsRejected) {
  expect_rejected({"particles.explicit.1.position=[0.0009, 0.0]"}, {"particles", "particles 0 and 1", "overlap"});
  // Within the stated tolerance (1e-3 of the smaller radius) it is accepted.
  const auto rc = io::load_config_text(kBase, "test.toml", {"particles.explicit.1.position=[0.0009999999, 0.0]"});
  EXPECT_EQ(rc.scene.particles.size(), 2u);
}

TEST(Config, UnsupportedLawCombinationListsTheSupportedOnes) {
  expect_rejected({"contact.tangential=\"magic\""}, {"contact.normal", "not a supported combination", "hertz + mindlin_noslip"});
}

TEST(Config, SyntaxErrorNamesLineAndColumn) {
  expect_rejected({}, {"test.toml:3", "syntax"}, "[run]\nsteps = 1\n = = \n");
}

TEST(Config, SetOverrideReachesNestedArrayElements) {
  const auto rc = io::load_config_text(kBase, "test.toml", {"particles.explicit.1.radius=4e-4", "walls.0.material=\"glass\""});
  EXPECT_DOUBLE_EQ(rc.scene.particles[1].radius, 4e-4);
}

// Every key of every shipped config (and a test's, for explicit particles), as resolved (defaults written back: every key the loader
// read), has a row in its table's section of docs/config.md: a key added to the loader and to
// a config but not to the reference fails here, naming it.
TEST(Config, EveryResolvedKeyOfTheShippedConfigsIsDocumented) {
  std::ifstream in(GRANARIA_SOURCE_DIR "/docs/config.md");
  ASSERT_TRUE(in) << "docs/config.md";
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  // The row of `key` in the section headed `[table]` or `[[table]]` (up to the next heading),
  // or "" if there is none.
  auto heading = [](const std::string& l, const std::string& table) {
    return !l.empty() && l[0] == '#' &&
           (l.find("`[" + table + "]`") != std::string::npos || l.find("`[[" + table + "]]`") != std::string::npos);
  };
  auto row = [&](const std::string& table, const std::string& key) -> std::string {
    bool in_section = false;
    for (const std::string& l : lines) {
      if (!l.empty() && l[0] == '#') {
        in_section = heading(l, table);
        continue;
      }
      if (in_section && l.rfind("| ", 0) == 0 && l.substr(0, l.find('|', 1)).find("`" + key + "`") != std::string::npos)
        return l;
    }
    return "";
  };
  auto has_section = [&](const std::string& table) {
    return std::any_of(lines.begin(), lines.end(), [&](const std::string& l) { return heading(l, table); });
  };
  std::vector<std::filesystem::path> files;
  for (const char* dir : {"/configs", "/configs/tradeoff"})
    for (const auto& e : std::filesystem::directory_iterator(std::string(GRANARIA_SOURCE_DIR) + dir))
      if (e.path().extension() == ".toml") files.push_back(e.path());
  ASSERT_GE(files.size(), 8u);
  std::sort(files.begin(), files.end());
  files.push_back(GRANARIA_SOURCE_DIR "/tests/centre_on_centre.toml");  // [[particles.explicit]]
  size_t keys = 0;
  std::set<std::string> missing;
  std::function<void(const toml::table&, const std::string&)> walk = [&](const toml::table& t, const std::string& path) {
    for (const auto& [k, v] : t) {
      const std::string key(k.str());
      const std::string sub = path.empty() ? key : path + "." + key;
      const auto* a = v.as_array();
      if (const auto* tt = v.as_table()) {
        walk(*tt, sub);
      } else if (a && !a->empty() && a->front().is_table() && has_section(sub)) {
        for (const auto& e : *a) walk(*e.as_table(), sub);
      } else if (a && !a->empty() && a->front().is_table()) {
        // An array of inline tables documented in its key's row (`classes`: `{diameter, count}`).
        const std::string r = path.empty() ? "" : row(path, key);
        for (const auto& e : *a)
          for (const auto& [ik, iv] : *e.as_table()) {
            ++keys;
            if (r.empty() || r.find(std::string(ik.str())) == std::string::npos)
              missing.insert(sub + "." + std::string(ik.str()));
          }
      } else {
        ++keys;
        if (path.empty() || row(path, key).empty()) missing.insert(sub);
      }
    }
  };
  for (const auto& f : files) {
    const auto rc = io::load_config(f, {});
    walk(toml::parse(rc.resolved_toml), "");
  }
  EXPECT_GT(keys, 100u);
  for (const std::string& m : missing) ADD_FAILURE() << "docs/config.md has no row for '" << m << "'";
}

// TOML's inf and nan are numbers to the parser, and no key takes them: a density of inf had
// passed validation as "time step must be > 0" (naming no key), a jitter of inf or a gravity of
// nan as a blow-up at step 0. Each is refused naming its key, in a scalar and in a vector.
TEST(Config, NonFiniteNumbersAreRejectedNamingTheKey) {
  expect_rejected({"materials.0.density=inf"}, {"materials[0].density", "finite", "inf"});
  expect_rejected({"materials.0.youngs_modulus=-inf"}, {"materials[0].youngs_modulus", "finite"});
  expect_rejected({"time.dt=nan"}, {"time.dt", "finite", "nan"});
  expect_rejected({"physics.gravity=[0.0, nan, 0.0]"}, {"physics.gravity", "finite", "nan"});
  expect_rejected({"particles.explicit.0.velocity=[inf, 0.0]"}, {"particles.explicit[0].velocity", "finite"});
}

// A folder given as the config is named as one (it had read as an empty config: "key
// 'run.steps' is required").
TEST(Config, AFolderGivenAsTheConfigIsNamedAsOne) {
  try {
    (void)io::load_config(GRANARIA_SOURCE_DIR "/configs", {});
    FAIL() << "accepted a folder";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("is a folder, not a config file"), std::string::npos) << e.what();
  }
}

// --set time.dt on a config that gives time.dt_fraction (or the other way round) replaces it:
// [time] takes exactly one of them, and the documented --set time.dt=... had been refused on
// every shipped config ("give exactly one of the two").
TEST(Config, SetOfOneTimeStepKeyReplacesTheOther) {
  const std::string frac = std::string(kBase).replace(std::string(kBase).find("dt = 1e-8"), 9, "dt_fraction = 0.5");
  const auto a = io::load_config_text(frac, "test.toml", {"time.dt=1e-9"});
  EXPECT_EQ(a.scene.dt, 1e-9);
  EXPECT_EQ(a.resolved_toml.find("dt_fraction"), std::string::npos) << a.resolved_toml;
  const auto b = io::load_config_text(kBase, "test.toml", {"time.dt_fraction=0.25"});
  EXPECT_DOUBLE_EQ(b.dt_fraction, 0.25);
  // A number for dt also drops safety_fraction, which goes only with dt = "auto".
  const std::string automatic =
      std::string(kBase).replace(std::string(kBase).find("dt = 1e-8"), 9, "dt = \"auto\"\nsafety_fraction = 0.1");
  EXPECT_EQ(io::load_config_text(automatic, "test.toml", {"time.dt=1e-9"}).scene.dt, 1e-9);
}

// --set into an array the config does not have (walls.0.enabled on a [silo] config, whose
// walls are not [[walls]]) says so, instead of "'walls' must be an array of tables".
TEST(Config, SetIntoAMissingArrayNamesIt) {
  std::string no_walls = kBase;
  no_walls.erase(no_walls.find("[[walls]]"), no_walls.find("[[particles.explicit]]") - no_walls.find("[[walls]]"));
  expect_rejected({"walls.0.enabled=false"}, {"walls.0.enabled", "has no array 'walls'", "[silo]"}, no_walls);
}

// The snapshot folder and the settle packing are written in the run folder (docs/config.md):
// a path that leaves it (absolute, or with ..) could write over another run's files.
TEST(Config, OutputPathsThatLeaveTheRunFolderAreRejected) {
  const std::string root = GRANARIA_SOURCE_DIR;
  auto message = [&](const std::string& cfg, const std::string& set) {
    try {
      (void)io::load_config(root + "/configs/" + cfg, {set});
      return std::string("accepted");
    } catch (const InputError& e) {
      return std::string(e.what());
    }
  };
  for (const std::string v : {"/tmp/elsewhere", "../other_run/snapshots", "a/../../b"}) {
    const std::string m = message("hard.toml", "snapshots.folder=\"" + v + "\"");
    EXPECT_NE(m.find("snapshots.folder"), std::string::npos) << m;
    EXPECT_NE(m.find("inside the run folder"), std::string::npos) << m;
    EXPECT_NE(m.find("hard.toml"), std::string::npos) << m;
  }
  // Nor over the run's own files: its config, log, summary, records or checkpoints.
  for (const std::string v : {"../packing.h5", "config.toml", "run.log", "summary.json", "checkpoints/ckpt_000000000400.h5",
                              "./checkpoints/ckpt_000000000400.h5", "./blowup/x.h5", "sub/", "."})
    EXPECT_NE(message("fill.toml", "settle.packing_file=\"" + v + "\"").find("settle.packing_file"), std::string::npos) << v;
  for (const std::string v : {"checkpoints", "./checkpoints", "blowup/snaps"})
    EXPECT_NE(message("hard.toml", "snapshots.folder=\"" + v + "\"").find("snapshots.folder"), std::string::npos) << v;
  EXPECT_EQ(message("hard.toml", "snapshots.folder=\"frames/a\""), "accepted");
  EXPECT_EQ(message("fill.toml", "settle.packing_file=\"out/packing.h5\""), "accepted");
}
