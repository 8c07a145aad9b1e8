// `lensqc register` end to end on synthetic meshes written to PLY: the result file's pose and
// fields, --aligned, --views FILE, --init FILE and bad usage.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "cli/args.h"
#include "cli/commands.h"
#include "cli/common.h"
#include "core/errors.h"
#include "metrology/mesh_io.h"
#include "qc/lens/json_io.h"
#include "height_field.h"
#include "test_util.h"

namespace lensqc {
namespace {

Mesh Grid(double x0, double x1, double y0, double y1, double h) {
  return testing::HeightFieldMesh(testing::FreeformHeight, x0, x1, y0, y1, h);
}

Mat4 RowMajor(const nlohmann::json& j) {
  Mat4 m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = j[r][c].get<double>();
  return m;
}

class RegisterCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir();
    truth_ = Rigid3d::FromAxisAngle(Vec3(0.2, 1, 0.3), 0.3, Vec3(10, -2, 4));
    metrology::WriteMesh(Grid(-40, 15, -25, 25, 1.0), dir_ / "fixed.ply");
    Mesh moving = Grid(-15, 40, -25, 25, 1.0);
    moving.Transform(truth_.Inverse());
    metrology::WriteMesh(moving, dir_ / "moving.ply");
    const Rigid3d start =
        Rigid3d::FromAxisAngle(Vec3(1, 0, 0), 0.03, Vec3(0.8, -0.5, 0.6)) * truth_;
    std::ofstream(dir_ / "init.json")
        << nlohmann::json{{"fixed_from_moving", qc::RigidJson(start)}}.dump();
  }
  std::vector<std::string> Base() const {
    return {(dir_ / "fixed.ply").string(),
            (dir_ / "moving.ply").string(),
            "--init",
            (dir_ / "init.json").string(),
            "--samples",
            "1000,40000",
            "--pixels",
            "192",
            "--trim",
            "8,3",
            "--out",
            (dir_ / "result.json").string(),
            "--quiet"};
  }
  nlohmann::json Result() const {
    std::ifstream in(dir_ / "result.json");
    nlohmann::json j;
    in >> j;
    return j;
  }
  std::filesystem::path dir_;
  Rigid3d truth_;
};

TEST_F(RegisterCli, WritesThePoseAndTheAlignedMesh) {
  std::vector<std::string> argv = Base();
  argv.insert(argv.end(), {"--aligned", (dir_ / "aligned.ply").string()});
  ASSERT_EQ(cli::RunRegister(argv), cli::kExitOk);
  const nlohmann::json j = Result();
  const nlohmann::json& r = j.at("registration");
  const Rigid3d got = Rigid3d::FromMatrix4(RowMajor(r.at("fixed_from_moving")), "result", 1e-6);
  EXPECT_TRUE(testing::PosesNear(got, truth_, 100, 1000));  // 0.1 mm, 1 mrad on 1 mm sampling
  EXPECT_TRUE(r.at("converged").get<bool>());
  EXPECT_GT(r.at("evaluations").get<int>(), 0);
  EXPECT_GT(r.at("seconds").get<double>(), 0);
  EXPECT_GT(r.at("overlap_fraction").get<double>(), 0.5);
  EXPECT_LT(r.at("residual_rms").get<double>(), 0.05);
  EXPECT_EQ(r.at("levels").size(), 2u);
  EXPECT_EQ(j.at("options").at("pixels").get<int>(), 192);
  EXPECT_GT(r.at("levels")[1].at("samples").get<long>(), 0);
  const Mesh aligned = metrology::ReadMesh(dir_ / "aligned.ply");
  const Mesh moving = metrology::ReadMesh(dir_ / "moving.ply");
  ASSERT_EQ(aligned.NumVertices(), moving.NumVertices());
  EXPECT_LT((aligned.vertices[0] - truth_ * moving.vertices[0]).norm(), 0.2);
}

TEST_F(RegisterCli, ReadsExplicitViews) {
  std::ofstream(dir_ / "views.json")
      << R"({"views": [{"direction": [0, 0, -1], "center": [0, 0, 0], "half_width": 25},
                        {"direction": [0.4, 0, -1], "center": [0, 0, 0]}]})";
  std::vector<std::string> argv = Base();
  argv.insert(argv.end(), {"--views", (dir_ / "views.json").string()});
  ASSERT_EQ(cli::RunRegister(argv), cli::kExitOk);
  const nlohmann::json r = Result().at("registration");
  EXPECT_EQ(r.at("views").size(), 2u);
  const Rigid3d got = Rigid3d::FromMatrix4(RowMajor(r.at("fixed_from_moving")), "result", 1e-6);
  EXPECT_TRUE(testing::PosesNear(got, truth_, 150, 2000));
}

TEST_F(RegisterCli, AutomaticInitialGuess) {
  std::vector<std::string> argv = Base();
  argv[3] = "auto";
  ASSERT_EQ(cli::RunRegister(argv), cli::kExitOk);
  const nlohmann::json j = Result();
  EXPECT_GT(j.at("initial_guess").at("candidates_scored").get<int>(), 10);
  const Rigid3d got =
      Rigid3d::FromMatrix4(RowMajor(j.at("registration").at("fixed_from_moving")), "result", 1e-6);
  EXPECT_TRUE(testing::PosesNear(got, truth_, 100, 1000));
}

TEST_F(RegisterCli, RejectsBadUsageAndFiles) {
  std::vector<std::string> no_out = Base();
  no_out.erase(no_out.end() - 3, no_out.end() - 1);  // drop --out FILE
  EXPECT_THROW(cli::RunRegister(no_out), cli::UsageError);
  std::vector<std::string> bad_levels = Base();
  bad_levels[5] = "1000";  // one sample count for two trim depths
  EXPECT_THROW(cli::RunRegister(bad_levels), cli::UsageError);
  std::ofstream(dir_ / "bad_init.json") << R"({"fixed_from_moving": [[1, 0, 0]]})";
  std::vector<std::string> bad_init = Base();
  bad_init[3] = (dir_ / "bad_init.json").string();
  EXPECT_THROW(cli::RunRegister(bad_init), InvalidInputError);
  std::ofstream(dir_ / "bad_views.json") << R"([{"direction": [0, 0, 0], "center": [0, 0, 0]}])";
  std::vector<std::string> bad_views = Base();
  bad_views.insert(bad_views.end(), {"--views", (dir_ / "bad_views.json").string()});
  EXPECT_THROW(cli::RunRegister(bad_views), InvalidInputError);
}

}  // namespace
}  // namespace lensqc
