// The options table: every option set to a non-default value through each of its entry points
// (command line, manifest, tolerance file, JSON in) reaches the struct and comes back out in
// result.json's "options"; names, aliases, ranges, strict numbers and repeated names.
#include "qc/check/options.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <set>

#include "cli/args.h"
#include "cli/commands.h"
#include "core/errors.h"
#include "qc/plant/batch.h"
#include "qc/lens/json_io.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path WriteText(const fs::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// A number inside the row's range, away from `avoid`.
double NumberInRange(const OptionSpec& s, double avoid, bool integer) {
  const OptionRange& r = s.range;
  std::vector<double> candidates;
  if (std::isfinite(avoid)) candidates.push_back(integer ? avoid + 1 : avoid * 1.5 + 0.25);
  if (std::isfinite(r.min) && std::isfinite(r.max)) {
    candidates.push_back(integer ? std::floor((r.min + r.max) / 2) : (r.min + r.max) / 2);
    candidates.push_back(integer ? std::floor((r.min + 3 * r.max) / 4) : (r.min + 3 * r.max) / 4);
  }
  if (std::isfinite(r.min)) candidates.push_back(r.min + (integer ? 2 : 1.75));
  candidates.push_back(integer ? 7 : 0.375);
  for (double c : candidates) {
    const bool above = r.min_open ? c > r.min : c >= r.min;
    const bool below = r.max_open ? c < r.max : c <= r.max;
    if (above && below && c != avoid) return c;
  }
  ADD_FAILURE() << s.name << ": no test value in range";
  return 0;
}

// Test values of rows whose generic one (below) would not be valid; empty while none needs one.
const std::map<std::string, json> kTestValues = {
    {"prp_mm", json::array({1.5, -2.0})},  // a point: two numbers
    {"hold", "rz"},                        // a valid subset of E's components
    {"rx", "-1.00 -0.50 90"},              // a prescription ParsePrescription reads
    {"fitting_mm", json::array({3.0, -1.5})},  // a point: two numbers
};

// A job file that sets no option (the command line and a manifest read it at once).
std::string TestJobFile() {
  static const std::string path = [] {
    const fs::path p = lensqc::testing::ScratchDir("options") / "job.dcs";
    std::ofstream(p) << "DO=R\n";
    return p.string();
  }();
  return path;
}

// A valid non-default value of the row, as JSON.
json TestValue(const OptionSpec& s) {
  if (const auto it = kTestValues.find(std::string(s.name)); it != kTestValues.end())
    return it->second;
  if (s.name == "job_file") return TestJobFile();
  const CheckOptions defaults;
  const json current = OptionToJson(defaults, s);
  if (current.is_string() && !std::holds_alternative<OptionChoice>(s.field))
    return current.get<std::string>() + "-test";
  if (const auto* c = std::get_if<OptionChoice>(&s.field)) {
    for (std::string_view n : c->names)
      if (n != current.get<std::string>() && n != "µm") return std::string(n);
  }
  if (s.IsFlag()) return !current.get<bool>();
  if (current.is_array()) {
    const bool integer = current[0].is_number_integer();
    json list = json::array();
    for (const json& v : current) {
      const double d = NumberInRange(s, v.get<double>(), integer);
      list.push_back(integer ? json(static_cast<int>(d)) : json(d));
    }
    return list;
  }
  const bool integer = current.is_number_integer() ||
                       std::holds_alternative<std::optional<int>& (*)(CheckOptions&)>(s.field);
  const double avoid = current.is_null() ? std::nan("") : current.get<double>();
  const double d = NumberInRange(s, avoid, integer);
  return integer ? json(static_cast<int>(d)) : json(d);
}

// The value as typed on a command line or in a manifest cell.
std::string AsText(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_array()) {
    std::string out;
    for (const json& x : v) out += (out.empty() ? "" : ",") + AsText(x);
    return out;
  }
  return v.dump();
}

// The struct differs from the defaults in exactly the row's option, and shows `value` for it.
void ExpectOnlyChanged(const CheckOptions& o,
                       const OptionSpec& s,
                       const json& value,
                       const std::string& how) {
  const json got = CheckOptionsToJson(o), base = CheckOptionsToJson(CheckOptions{});
  for (const auto& [key, v] : got.items()) {
    if (key == s.name) {
      EXPECT_EQ(v, value) << how << ": " << s.name;
    } else if (key != "design" && key != "measured" && key != "lens_id") {
      EXPECT_EQ(v, base[key]) << how << ": setting " << s.name << " changed " << key;
    }
  }
}

CheckOptions FromCommandLine(const std::vector<std::string>& argv) {
  cli::Args args("check", "test");
  cli::AddCheckSettingsOptions(args);
  EXPECT_TRUE(args.Parse(argv));
  return cli::CheckSettingsFrom(args);
}

// watch takes one --design per design: a repeated option keeps every value in order, while any
// other option given twice is still an error.
TEST(Args, RepeatedOptionKeepsEveryValueInOrder) {
  cli::Args args("watch", "test");
  args.RepeatedOption("design", "FILE", "a design").Option("out", "DIR", "output");
  EXPECT_TRUE(args.Parse({"--design", "b.step", "--out", "o", "--design=a.step"}));
  EXPECT_EQ(args.GetAll("design"), (std::vector<std::string>{"b.step", "a.step"}));
  EXPECT_TRUE(args.GetAll("out").size() == 1);
  cli::Args once("watch", "test");
  once.RepeatedOption("design", "FILE", "a design").Option("out", "DIR", "output");
  EXPECT_THROW(once.Parse({"--out", "a", "--out", "b"}), cli::UsageError);
  cli::Args none("watch", "test");
  none.RepeatedOption("design", "FILE", "a design");
  EXPECT_TRUE(none.Parse({}));
  EXPECT_TRUE(none.GetAll("design").empty());
}

TEST(OptionTable, NamesAreUniqueSnakeCaseAndFlagsFollowThem) {
  std::set<std::string> names;
  for (const OptionSpec& s : CheckOptionTable()) {
    EXPECT_TRUE(names.insert(std::string(s.name)).second) << s.name;
    for (char c : s.name) EXPECT_TRUE(std::islower(c) || std::isdigit(c) || c == '_') << s.name;
    EXPECT_FALSE(s.doc.empty()) << s.name;
    EXPECT_EQ(FindOption(s.name), &s);
    EXPECT_EQ(FindOption(s.Flag().substr(2)), &s);
    for (std::string_view a : s.aliases) {
      EXPECT_TRUE(names.insert(std::string(a)).second) << a;
      EXPECT_EQ(FindOption(a), &s);
    }
  }
  EXPECT_EQ(FindOption("refractive-index")->name, "refractive_index");
  EXPECT_EQ(FindOption("index")->name, "refractive_index");
  EXPECT_EQ(FindOption("sphere-dpt")->name, "mean_sphere_dpt");
  EXPECT_EQ(FindOption("probe-radius")->name, "probe_radius_mm");
  EXPECT_EQ(FindOption("depth_stage")->Flag(), "--no-depth-stage");
  EXPECT_EQ(FindOption("colour"), nullptr);
}

TEST(OptionTable, DefaultsAreValid) {
  CheckOptions o;
  o.design_path = "d.step";
  o.measured_path = "m.xyz";
  EXPECT_NO_THROW(o.Validate());
  for (const OptionSpec& s : CheckOptionTable()) {
    CheckOptions t;
    SetOptionFromJson(t, s, TestValue(s), "test");  // every test value is in range
    EXPECT_NO_THROW(ValidateOptionTable(t)) << s.name;
  }
}

// The round trip: every option through every entry point that offers it.
TEST(OptionTable, EveryOptionRoundTripsThroughEveryEntryPoint) {
  const fs::path dir = testing::ScratchDir();
  size_t cli = 0, manifest = 0, tolerance = 0;
  for (const OptionSpec& s : CheckOptionTable()) {
    const json value = TestValue(s);
    SCOPED_TRACE(std::string(s.name) + " = " + value.dump());
    // JSON in (every option), and JSON out of a struct read back.
    const CheckOptions from_json =
        CheckOptionsFromJson(json{{std::string(s.name), value}}, CheckOptions{}, "test.json");
    ExpectOnlyChanged(from_json, s, value, "JSON in");
    const json out = CheckOptionsToJson(from_json);
    EXPECT_EQ(CheckOptionsToJson(CheckOptionsFromJson(out, CheckOptions{}, "out")), out);
    if (s.places & kCommandLine) {
      ++cli;
      std::vector<std::string> argv = {s.Flag()};
      if (!s.IsFlag()) argv.push_back(AsText(value));
      ExpectOnlyChanged(FromCommandLine(argv), s, value, "command line");
      for (const std::string& alias : s.AliasFlags()) {
        argv[0] = alias;
        ExpectOnlyChanged(FromCommandLine(argv), s, value, "command line alias " + alias);
      }
    }
    if (s.places & kManifest) {
      ++manifest;
      const fs::path csv = WriteText(dir / "m.csv", "lens_id,design,measured," +
                                                        std::string(s.name) + "\nL1,d.step,m.xyz," +
                                                        AsText(value) + "\nL2,d.step,m.xyz,\n");
      const std::vector<ManifestEntry> e = ReadManifest(csv);
      ASSERT_EQ(e.size(), 2u);
      // A file cell is found beside the manifest, as design and measured are.
      const json in_manifest =
          s.value_name == "FILE" ? json((dir / AsText(value)).string()) : value;
      ExpectOnlyChanged(OptionsForEntry(e[0], CheckOptions{}), s, in_manifest, "manifest");
      ExpectOnlyChanged(OptionsForEntry(e[1], CheckOptions{}), s, OptionToJson(CheckOptions{}, s),
                        "manifest empty cell");
    }
    if (s.places & kToleranceFile) {
      ++tolerance;
      const fs::path file = WriteText(dir / "t.json", json{{std::string(s.name), value}}.dump());
      CheckOptions o;
      ApplyToleranceFile(file, o);
      ExpectOnlyChanged(o, s, value, "tolerance file");
    }
  }
  EXPECT_GE(cli, 17u);
  EXPECT_GE(manifest, 16u);
  EXPECT_EQ(tolerance, 10u);  // 4 surface and power limits, 4 placement limits, 2 uncertainties
}

TEST(OptionTable, NamedFieldsReachTheirStructMembers) {
  CheckOptions o =
      FromCommandLine({"--refractive-index", "1.6", "--sphere-dpt", "0.5", "--probe-radius", "1",
                       "--no-depth-stage", "--pv-um", "off", "--face", "2", "--units", "um"});
  EXPECT_EQ(o.refractive_index, 1.6);
  EXPECT_EQ(o.tolerances.mean_sphere_dpt, 0.5);
  EXPECT_EQ(o.probe_radius_mm, 1.0);
  EXPECT_FALSE(o.registration.depth_buffer_stage);
  EXPECT_TRUE(std::isnan(o.tolerances.pv_um));
  EXPECT_EQ(o.face, 2);
  EXPECT_EQ(o.units, metrology::LengthUnit::kMicrometre);
  o = CheckOptionsFromJson(json{{"exact_robust_kernel", "tukey"},
                                {"depth_algorithm", "praxis"},
                                {"depth_pixels", {64, 128}},
                                {"guess_coarse_angle_steps", 12},
                                {"uncertainty_um", nullptr},
                                {"exact_exclude_outside_face", false}},
                           CheckOptions{}, "t");
  EXPECT_EQ(o.registration.exact.robust_kernel, registration::RobustKernel::kTukey);
  EXPECT_EQ(o.registration.depth_buffer.optimiser.algorithm,
            registration::OptimiserAlgorithm::kPraxis);
  EXPECT_EQ(o.registration.depth_buffer.pixels, (std::vector<int>{64, 128}));
  EXPECT_EQ(o.registration.initial_guess.coarse_angle_steps, 12);
  EXPECT_TRUE(std::isnan(o.uncertainty_um));
  EXPECT_FALSE(o.registration.exact.exclude_outside_face);
}

TEST(OptionTable, ResultJsonHoldsEveryOptionIncludingRegistration) {
  const json j = CheckOptionsToJson(CheckOptions{});
  for (const OptionSpec& s : CheckOptionTable()) EXPECT_TRUE(j.contains(s.name)) << s.name;
  EXPECT_EQ(j["depth_chords_mm"], json({0.05, 0.01, 0.002}));
  EXPECT_EQ(j["exact_robust_kernel"], "huber");
  EXPECT_EQ(j["units"], "mm");
  EXPECT_TRUE(j["face"].is_null());
  EXPECT_TRUE(j["uncertainty_um"].is_null());
  EXPECT_EQ(j.size(), CheckOptionTable().size() + 3);  // + design, measured, lens_id
  // CheckOptionsJson (result.json and the history) is this object.
  EXPECT_EQ(json::parse(CheckOptionsJson(CheckOptions{})), j);
}

std::string Message(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(OptionTable, MessagesNameTheOptionAsTheUserTypesIt) {
  CheckOptions o;
  o.design_path = "d";
  o.measured_path = "m";
  o.refractive_index = 5;
  EXPECT_EQ(Message([&] { o.Validate(); }), "--refractive-index must be in (1, 3) or 'auto', got 5");
  o = CheckOptions{};
  o.tolerances.pv_um = -1;
  EXPECT_EQ(Message([&] { o.tolerances.Validate(); }), "--pv-um must be > 0 um or 'off', got -1");
  o = CheckOptions{};
  o.registration.depth_buffer.pixels = {4};
  EXPECT_EQ(Message([&] { ValidateOptionTable(o); }), "depth_pixels must be in [8, 16384], got 4");
  EXPECT_EQ(Message([] { FromCommandLine({"--index", "7"}); }), "--index must be in (1, 3) or 'auto', got 7");
  EXPECT_EQ(Message([] {
              FromCommandLine({"--pv-um", "0x10"});
            }),
            "--pv-um: '0x10' is not a decimal number or 'off'");
  EXPECT_EQ(Message([] {
              FromCommandLine({"--units", "inch"});
            }),
            "--units: 'inch' is not one of mm, um, µm or m");
  EXPECT_EQ(Message([] {
              FromCommandLine({"--pv-um", "5", "--pv-um", "6"});
            }),
            "option --pv-um given twice");
  EXPECT_EQ(Message([] {
              FromCommandLine({"--index", "1.5", "--refractive-index", "1.6"});
            }),
            "options --index and --refractive-index are the same option, given twice");
  EXPECT_EQ(Message([] {
              CheckOptionsFromJson(json{{"index", 1.5}}, CheckOptions{}, "r.json");
            }),
            "r.json: unknown option 'index' (its name is 'refractive_index')");
}

// --options FILE repeats an earlier check: a result.json's "options" (or a plain object), then the
// tolerance file, then the command line, each overriding the one before.
TEST(OptionsFile, ResultJsonSeedsTheOptionsAndTheCommandLineOverrides) {
  const fs::path dir = testing::ScratchDir();
  CheckOptions earlier;
  earlier.design_path = "d.step";
  earlier.measured_path = "m.xyz";
  earlier.tolerances.pv_um = 7;
  earlier.tolerances.rms_um = 3;
  earlier.registration.exact.max_iterations = 9;
  const fs::path result =
      WriteText(dir / "result.json",
                json{{"verdict", "pass"}, {"options", CheckOptionsToJson(earlier)}}.dump(2));
  const CheckOptions same = ReadOptionsFile(result, CheckOptions{});
  EXPECT_EQ(CheckOptionsToJson(same), CheckOptionsToJson(earlier));
  const fs::path tol = WriteText(dir / "t.json", R"({"rms_um": 4, "cylinder_dpt": 0.5})");
  const CheckOptions o = FromCommandLine(
      {"--options", result.string(), "--tolerances", tol.string(), "--cylinder-dpt", "0.6"});
  EXPECT_EQ(o.tolerances.pv_um, 7.0);         // from the result.json
  EXPECT_EQ(o.tolerances.rms_um, 4.0);        // the tolerance file over it
  EXPECT_EQ(o.tolerances.cylinder_dpt, 0.6);  // the command line over both
  EXPECT_EQ(o.registration.exact.max_iterations, 9);
  EXPECT_EQ(o.design_path, "d.step");
  const fs::path plain = WriteText(dir / "o.json", R"({"jet_k": 30, "colour": 1})");
  EXPECT_EQ(Message([&] { ReadOptionsFile(plain, CheckOptions{}); }),
            plain.string() + ": unknown option 'colour'");
}

// Text and path fields (for options still to come, such as a fixture file), on rows made here.
TEST(OptionTable, TextAndPathFieldsReadAndWriteAsGiven) {
  const OptionSpec text{"label",
                        {},
                        "",
                        "T",
                        OptionField(+[](CheckOptions& o) -> std::string& { return o.lens_id; }),
                        {},
                        "",
                        0,
                        "a text"};
  const OptionSpec path{
      "file",
      {},
      "",
      "FILE",
      OptionField(+[](CheckOptions& o) -> std::filesystem::path& { return o.design_path; }),
      {},
      "",
      0,
      "a path"};
  CheckOptions o;
  SetOptionFromText(o, text, "L 7", "--label");
  SetOptionFromText(o, path, "a/b.step", "--file");
  EXPECT_EQ(o.lens_id, "L 7");
  EXPECT_EQ(o.design_path, "a/b.step");
  EXPECT_EQ(OptionToJson(o, text), "L 7");
  EXPECT_EQ(OptionToJson(o, path), "a/b.step");
  EXPECT_EQ(OptionToText(o, path), "a/b.step");
  SetOptionFromJson(o, path, "c.step", "f.json: file");
  EXPECT_EQ(o.design_path, "c.step");
  EXPECT_EQ(Message([&] { SetOptionFromJson(o, text, 5, "f.json: label"); }),
            "f.json: label must be a string");
  EXPECT_NO_THROW(ValidateOptionTable(o));
}

TEST(ParseDecimal, AcceptsDecimalNumbersOnly) {
  for (const char* ok : {"1", "-2.5", "+3", ".5", "5.", "1e-3", "1E+2", "0"})
    EXPECT_TRUE(ParseDecimal(ok).has_value()) << ok;
  EXPECT_EQ(*ParseDecimal("-2.5e1"), -25.0);
  for (const char* bad : {"0x10", "0x1p-2", "inf", "-inf", "nan", "1.5x", " 1", "1 ", "", "-", "e5",
                          "1e", ".", "1e400", "1,5", "１"})
    EXPECT_FALSE(ParseDecimal(bad).has_value()) << bad;
  EXPECT_EQ(*ParseDecimalInt("12"), 12);
  EXPECT_EQ(*ParseDecimalInt("-3"), -3);
  EXPECT_EQ(*ParseDecimalInt("+4"), 4);
  for (const char* bad : {"1.0", "1e3", "0x10", "99999999999", "", "-", "+-1", "3 "})
    EXPECT_FALSE(ParseDecimalInt(bad).has_value()) << bad;
}

TEST(ToleranceFile, SkipsABomAndRejectsRepeatedKeys) {
  const fs::path dir = testing::ScratchDir();
  CheckOptions o;
  ApplyToleranceFile(WriteText(dir / "bom.json", "\xEF\xBB\xBF{\"pv_um\": 4}"), o);
  EXPECT_EQ(o.tolerances.pv_um, 4.0);
  const fs::path twice = WriteText(dir / "twice.json", R"({"pv_um": 4, "rms_um": 1, "pv_um": 5})");
  EXPECT_EQ(Message([&] { ApplyToleranceFile(twice, o); }),
            twice.string() + ": key 'pv_um' appears twice");
  const fs::path alias =
      WriteText(dir / "alias.json", R"({"mean_sphere_dpt": 0.3, "sphere_dpt": 0.4})");
  EXPECT_NE(Message([&] { ApplyToleranceFile(alias, o); }).find("both set mean_sphere_dpt"),
            std::string::npos);
  const fs::path nested = WriteText(dir / "nested.json", R"({"a": {"b": 1, "b": 2}})");
  EXPECT_EQ(Message([&] { ReadJsonFile(nested); }), nested.string() + ": key 'b' appears twice");
  // The same key in different objects is fine.
  EXPECT_NO_THROW(ReadJsonFile(WriteText(dir / "ok.json", R"({"a": {"b": 1}, "c": {"b": 2}})")));
}

// Issue 27: a tolerance file's message said "or 'off'", which the file refuses (JSON has null);
// quoted keys and tokens are cut to 40 bytes; a file over the kind's limit or a named pipe is
// refused before it is read.
TEST(ToleranceFile, MessagesSayNullCutQuotesAndLimitTheSize) {
  const fs::path dir = testing::ScratchDir();
  CheckOptions o;
  const fs::path negative = WriteText(dir / "negative.json", R"({"pv_um": -1})");
  EXPECT_EQ(Message([&] { ApplyToleranceFile(negative, o); }),
            negative.string() + ": pv_um must be > 0 um or null (off), got -1");
  const fs::path word = WriteText(dir / "word.json", R"({"pv_um": "off"})");
  EXPECT_EQ(Message([&] { ApplyToleranceFile(word, o); }),
            word.string() + ": pv_um must be a number or null (off)");
  const std::string key(100000, 'k');
  const fs::path long_key = WriteText(dir / "key.json", "{\"" + key + "\": 1}");
  const std::string m = Message([&] { ApplyToleranceFile(long_key, o); });
  EXPECT_EQ(m.substr(0, m.find(" (known")),
            long_key.string() + ": unknown field '" + std::string(40, 'k') + "...'");
  const fs::path long_number =
      WriteText(dir / "number.json", "{\"pv_um\": 1" + std::string(500000, '1') + "}");
  EXPECT_EQ(Message([&] { ApplyToleranceFile(long_number, o); }),
            long_number.string() +
                ": not valid JSON: [json.exception.out_of_range.406] number overflow parsing '" +
                std::string(40, '1') + "...'");
  const fs::path huge =
      WriteText(dir / "huge.json", "{\"pv_um\": 1" + std::string(2 << 20, '1') + "}");
  EXPECT_EQ(Message([&] { ApplyToleranceFile(huge, o); }),
            huge.string() + ": 2097164 bytes, more than the 1 MiB a tolerance file may be");
  const fs::path twice = WriteText(dir / "twice.json", "{\"" + key + "\": 1, \"" + key + "\": 2}");
  EXPECT_EQ(Message([&] { ReadJsonFile(twice); }),
            twice.string() + ": key '" + std::string(40, 'k') + "...' appears twice");
  EXPECT_EQ(Message([&] { ReadOptionsFile(WriteText(dir / "opt.json", "{\"" + key + "\": 1}"), o); })
                .substr(0, 200),
            (dir / "opt.json").string() + ": unknown option '" + std::string(40, 'k') + "...'");
  EXPECT_EQ(Message([&] { ReadJsonFile("/dev/zero"); }),
            "/dev/zero: is not a regular file (a named pipe, a device or a socket); lensqc reads "
            "only files");
  EXPECT_EQ(JsonErrorText("syntax error; last read: '" + std::string(100, 'x') + "'"),
            "syntax error; last read: '" + std::string(40, 'x') + "...'");
  EXPECT_EQ(JsonErrorText("no quote"), "no quote");
}

TEST(Manifest, BomCrLinesRepeatedColumnsAndStrictNumbers) {
  const fs::path dir = testing::ScratchDir();
  // A spreadsheet's CSV: BOM, CR-only line ends.
  const std::vector<ManifestEntry> e = ReadManifest(WriteText(
      dir / "cr.csv", "\xEF\xBB\xBFlens_id,design,measured,index\rL1,d,m,1.6\rL2,d,m,\r"));
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].lens_id, "L1");
  EXPECT_EQ(e[1].line, 3);
  EXPECT_EQ(OptionsForEntry(e[0], CheckOptions{}).refractive_index, 1.6);
  auto error = [&](const std::string& text) {
    const fs::path p = WriteText(dir / "bad.csv", text);
    return Message([&] { ReadManifest(p); });
  };
  const std::string p = (dir / "bad.csv").string();
  EXPECT_EQ(error("lens_id,design,measured,pv_um\nL1,d,m,5\nL2,d,m,0x10\n"),
            p + ":3: column pv_um: '0x10' is not a decimal number or 'off'");
  EXPECT_EQ(error("lens_id,design,measured,rms_um\nL1,d,m,0x1p-2\n"),
            p + ":2: column rms_um: '0x1p-2' is not a decimal number or 'off'");
  EXPECT_EQ(error("lens_id,design,measured,aperture_mm\nL1,d,m,-4\n"),
            p + ":2: column aperture_mm must be >= 0 mm, got -4");
  EXPECT_EQ(error("lens_id,design,measured,pv_um,pv_um\nL1,d,m,1,2\n"),
            p + ":1: column 'pv_um' appears twice");
  EXPECT_EQ(error("lens_id,design,measured,index,refractive_index\nL1,d,m,1.5,1.6\n"),
            p + ":1: columns 'index' and 'refractive_index' both set refractive_index");
  EXPECT_EQ(error("lens_id,design,lens_id,measured\nL1,d,L1,m\n"),
            p + ":1: column 'lens_id' appears twice");
}

}  // namespace
}  // namespace lensqc::qc

namespace lensqc::qc {
namespace {

TEST(OptionTable, WhoAndWhereAreBoundedPrintableText) {
  for (const char* name : {"station", "operator", "job", "generator"}) {
    const OptionSpec* s = FindOption(name);
    ASSERT_NE(s, nullptr) << name;
    EXPECT_EQ(s->Flag(), std::string("--") + name);
    EXPECT_TRUE(s->places & kManifest) << name;
    EXPECT_TRUE(s->places & kCommandLine) << name;
    CheckOptions o;
    SetOptionFromText(o, *s, "Line 3 / Süd", s->Flag());
    EXPECT_EQ(OptionToText(o, *s), "Line 3 / Süd");
    SetOptionFromText(o, *s, std::string(64, 'x'), s->Flag());  // 64 is allowed
    auto message = [&](const std::string& text) {
      try {
        SetOptionFromText(o, *s, text, s->Flag());
      } catch (const InvalidInputError& e) {
        return std::string(e.what());
      }
      return std::string("no error");
    };
    const std::string long_text = message(std::string(65, 'x'));
    EXPECT_EQ(long_text.rfind(s->Flag() + ":", 0), 0u) << long_text;
    EXPECT_NE(long_text.find("65 characters"), std::string::npos) << long_text;
    EXPECT_NE(message("a\tb").find("character 2 is a control character"), std::string::npos);
    EXPECT_NE(message("a\nb").find("control character"), std::string::npos);
    EXPECT_NE(message("\xc3").find("not valid UTF-8"), std::string::npos);
    EXPECT_NE(message("\xc2\x85").find("control character"), std::string::npos);  // U+0085
    // The same rule from JSON and on a struct set by code.
    EXPECT_THROW(SetOptionFromJson(o, *s, std::string(65, 'y'), "r.json: station"),
                 InvalidInputError);
    CheckOptions bad;
    bad.job = "a\x7f";
    EXPECT_THROW(ValidateOptionTable(bad), InvalidInputError);
  }
}

}  // namespace
}  // namespace lensqc::qc
