// Issue 30's pairs (qc/plant/pair): the vertical and horizontal prism imbalance of a right and a
// left lens against ANSI Z80.1's 0.33 and 0.67 prism dioptres, known answers from prisms given
// by hand (base angles TABO in the design frame: the right eye's nose at +x, the left's at -x).
#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "qc/plant/pair.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;

PairLens Lens(char eye, double prism_dpt, double base_deg, Prism prescribed = {}) {
  PairLens l;
  l.dir = std::string(1, eye);
  l.eye = eye;
  l.job = "4711";
  l.verdict = Verdict::kPass;
  l.prism = Prism{prism_dpt, base_deg};
  l.prescribed = prescribed;
  return l;
}

TEST(Pair, YokedBaseDownPrismIsNotCounted) {
  const PairResult p = JudgePair(Lens('R', 1.5, 270), Lens('L', 1.5, 270));
  EXPECT_NEAR(p.vertical_imbalance_dpt, 0, 1e-12);
  EXPECT_NEAR(p.horizontal_imbalance_dpt, 0, 1e-12);
  EXPECT_EQ(p.verdict, Verdict::kPass) << p.reason;
}

TEST(Pair, VerticalImbalanceAgainstItsLimit) {
  EXPECT_EQ(JudgePair(Lens('R', 0.30, 90), Lens('L', 0, 0)).verdict, Verdict::kPass);
  const PairResult up_down = JudgePair(Lens('R', 0.2, 90), Lens('L', 0.2, 270));
  EXPECT_NEAR(up_down.vertical_imbalance_dpt, 0.4, 1e-12);  // up in one, down in the other add
  EXPECT_EQ(up_down.verdict, Verdict::kFail);
}

TEST(Pair, HorizontalBaseInAddsAndBaseInAgainstBaseOutCancels) {
  // 0.4 base in in each (R at 0 deg, L at 180 deg): 0.8 in all, above 0.67.
  const PairResult in_in = JudgePair(Lens('R', 0.4, 0), Lens('L', 0.4, 180));
  EXPECT_NEAR(in_in.horizontal_imbalance_dpt, 0.8, 1e-12);
  EXPECT_EQ(in_in.verdict, Verdict::kFail);
  // 0.6 base in in R, 0.6 base out in L (both at 0 deg): the eyes' prism cancels.
  const PairResult in_out = JudgePair(Lens('R', 0.6, 0), Lens('L', 0.6, 0));
  EXPECT_NEAR(in_out.horizontal_imbalance_dpt, 0, 1e-12);
  EXPECT_EQ(in_out.verdict, Verdict::kPass);
}

TEST(Pair, PrescribedPrismIsSubtracted) {
  // 2 base in prescribed in each eye, made 2.1 and 2.0: 0.1 in all.
  const PairResult rx = JudgePair(Lens('R', 2.1, 0, Prism{2, 0}), Lens('L', 2.0, 180, Prism{2, 180}));
  EXPECT_NEAR(rx.horizontal_imbalance_dpt, 0.1, 1e-9);
  EXPECT_EQ(rx.verdict, Verdict::kPass);
  // 1 base up prescribed for R only, made 1.1 up; L without: 0.1 vertical.
  const PairResult up = JudgePair(Lens('R', 1.1, 90, Prism{1, 90}), Lens('L', 0, 0));
  EXPECT_NEAR(up.vertical_imbalance_dpt, 0.1, 1e-9);
  EXPECT_EQ(up.verdict, Verdict::kPass);
  // Without subtracting it the same pair would fail.
  EXPECT_EQ(JudgePair(Lens('R', 1.1, 90), Lens('L', 0, 0)).verdict, Verdict::kFail);
}

TEST(Pair, AnUndeterminedPrismIsIndeterminateAndNotAPairIsAnError) {
  PairLens r = Lens('R', 0, 0);
  r.prism.reset();
  EXPECT_EQ(JudgePair(r, Lens('L', 0, 0)).verdict, Verdict::kIndeterminate);
  EXPECT_THROW(JudgePair(Lens('R', 0, 0), Lens('R', 0, 0)), InvalidInputError);
  PairLens other = Lens('L', 0, 0);
  other.job = "4712";
  EXPECT_THROW(JudgePair(Lens('R', 0, 0), other), InvalidInputError);
}

TEST(Pair, ReadsChecksResultsAndWritesPairJson) {
  const fs::path dir = lensqc::testing::ScratchRoot() / "pair";
  fs::remove_all(dir);
  fs::create_directories(dir / "r");
  fs::create_directories(dir / "l");
  std::ofstream(dir / "r" / "result.json")
      << R"({"lens_id": "job-r", "verdict": "pass", "options": {"job": "4711"},
            "lens_power": {"prism_dpt": 0.5, "prism_base_deg": 90},
            "job": {"job": "4711", "eye": "R", "prism_dpt": 0.25, "prism_base_deg": 90}})";
  std::ofstream(dir / "l" / "result.json")
      << R"({"lens_id": "job-l", "verdict": "fail", "options": {"job": "4711"},
            "lens_power": {"prism_dpt": null, "prism_base_deg": null}, "job": null})";
  const PairLens r = ReadPairLens(dir / "r", 'L');  // the job's eye wins over the caller's
  EXPECT_EQ(r.eye, 'R');
  EXPECT_EQ(r.job, "4711");
  ASSERT_TRUE(r.prism);
  EXPECT_DOUBLE_EQ(r.prism->prism_dpt, 0.5);
  EXPECT_DOUBLE_EQ(r.prescribed.prism_dpt, 0.25);
  const PairLens l = ReadPairLens(dir / "l", 'L');
  EXPECT_EQ(l.verdict, Verdict::kFail);
  EXPECT_FALSE(l.prism);
  PairLens l_known = l;
  l_known.prism = Prism{0, 0};
  const PairResult p = JudgePair(r, l_known);
  EXPECT_NEAR(p.vertical_imbalance_dpt, 0.25, 1e-12);
  WritePairJson(p, dir / "pair.json");
  std::ifstream in(dir / "pair.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["verdict"], "pass");
  EXPECT_EQ(j["job"], "4711");
  EXPECT_NEAR(j["vertical_imbalance_dpt"].get<double>(), 0.25, 1e-12);
  EXPECT_NEAR(j["right"]["error_base_up_dpt"].get<double>(), 0.25, 1e-12);
  EXPECT_TRUE(j["left"]["prism_dpt"].is_number());
  EXPECT_THROW(ReadPairLens(dir / "missing", 'R'), IoError);
}

// A batch's lenses: result.json files with a job section; one R and one L of a job pair.
void WriteResult(const fs::path& dir, const std::string& job, const std::string& eye,
                 double prism_up_dpt) {
  fs::create_directories(dir);
  std::ofstream(dir / "result.json")
      << nlohmann::json{{"lens_id", dir.filename().string()},
                        {"verdict", "pass"},
                        {"lens_power", {{"prism_dpt", prism_up_dpt}, {"prism_base_deg", 90}}},
                        {"job", job.empty() ? nlohmann::json()
                                            : nlohmann::json{{"job", job}, {"eye", eye}}}}
             .dump();
}

TEST(Pair, ABatchPairsOneRightAndOneLeftLensOfAJob) {
  const fs::path dir = lensqc::testing::ScratchRoot() / "pair-batch";
  fs::remove_all(dir);
  WriteResult(dir / "A1", "4711", "R", 0.5);
  WriteResult(dir / "B1", "", "", 0);          // no job: left out
  WriteResult(dir / "A2", "4711", "L", 0.1);
  WriteResult(dir / "C1", "4712", "R", 0);     // two right lenses of one job: no pair
  WriteResult(dir / "C2", "4712", "R", 0);
  WriteResult(dir / "D1", "4713", "L", 0);     // one lens alone: no pair, no note
  std::vector<std::string> notes;
  const std::vector<PairResult> pairs =
      FindPairs({dir / "A1", dir / "B1", dir / "A2", dir / "C1", dir / "C2", dir / "D1",
                 dir / "missing"},
                notes);
  ASSERT_EQ(pairs.size(), 1u);
  EXPECT_EQ(pairs[0].right.lens_id, "A1");
  EXPECT_EQ(pairs[0].left.lens_id, "A2");
  EXPECT_NEAR(pairs[0].vertical_imbalance_dpt, 0.4, 1e-12);
  EXPECT_EQ(pairs[0].verdict, Verdict::kFail);
  ASSERT_EQ(notes.size(), 1u);
  EXPECT_NE(notes[0].find("job 4712: 2 right and 0 left"), std::string::npos) << notes[0];
  EXPECT_EQ(PairLine(pairs[0]).rfind("pair 4711 (A1 R, A2 L): fail, vertical prism imbalance 0.400", 0),
            0u)
      << PairLine(pairs[0]);
}

}  // namespace
}  // namespace lensqc::qc
