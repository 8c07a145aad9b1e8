// qc::RegisterScanFiles, the pipeline behind `lensqc register`, at library level: two synthetic
// height-field meshes written to PLY with a known transform between them.
#include "qc/check/register_scans.h"

#include <gtest/gtest.h>

#include "core/errors.h"
#include "height_field.h"
#include "metrology/mesh_io.h"
#include "test_util.h"

namespace lensqc {
namespace {

class RegisterScanFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = testing::ScratchDir();
    truth_ = Rigid3d::FromAxisAngle(Vec3(0.2, 1, 0.3), 0.3, Vec3(10, -2, 4));
    metrology::WriteMesh(
        testing::HeightFieldMesh(testing::FreeformHeight, -40, 15, -25, 25, 1.0),
        dir_ / "fixed.ply");
    Mesh moving = testing::HeightFieldMesh(testing::FreeformHeight, -15, 40, -25, 25, 1.0);
    moving.Transform(truth_.Inverse());
    metrology::WriteMesh(moving, dir_ / "moving.ply");
    options_.fixed_path = dir_ / "fixed.ply";
    options_.moving_path = dir_ / "moving.ply";
    options_.registration.pixels = 192;
    options_.registration.levels = {{8, 1000}, {3, 40000}};
  }
  std::filesystem::path dir_;
  Rigid3d truth_;
  qc::RegisterScansOptions options_;
};

TEST_F(RegisterScanFiles, RecoversTheTransformFromANearbyStart) {
  options_.initial_fixed_from_moving =
      Rigid3d::FromAxisAngle(Vec3(1, 0, 0), 0.03, Vec3(0.8, -0.5, 0.6)) * truth_;
  options_.init_description = "init.json";
  const qc::RegisterScansResult r = qc::RegisterScanFiles(options_);
  EXPECT_TRUE(testing::PosesNear(r.registration.fixed_from_moving, truth_, 100, 1000));
  EXPECT_TRUE(r.registration.converged);
  EXPECT_FALSE(r.guess.has_value());
  ASSERT_EQ(r.registration.levels.size(), 2u);
  EXPECT_LE(r.registration.levels[0].samples, 1000);
  EXPECT_FALSE(r.gl_renderer.empty());

  const nlohmann::json j = qc::RegisterScansJson(r, options_);
  EXPECT_EQ(j.at("registration").at("levels").size(), 2u);
  EXPECT_EQ(j.at("registration").at("evaluations").get<int>(), r.registration.evaluations);
  EXPECT_EQ(j.at("options").at("init").get<std::string>(), "init.json");
  EXPECT_EQ(j.at("options").at("views").get<std::string>(), "auto");
  EXPECT_EQ(j.at("options").at("max_samples")[1].get<int>(), 40000);
  EXPECT_EQ(j.at("options").at("trim_spacings")[0].get<double>(), 8.0);
  EXPECT_FALSE(j.contains("initial_guess"));

  const Mesh aligned = qc::AlignedMovingMesh(r);
  ASSERT_EQ(aligned.NumVertices(), r.moving.NumVertices());
  EXPECT_TRUE(aligned.normals.empty());
  EXPECT_LT((aligned.vertices[0] - truth_ * r.moving.vertices[0]).norm(), 0.2);
}

TEST_F(RegisterScanFiles, AutomaticGuessFromIdentity) {
  options_.automatic_initial_guess = true;
  options_.init_description = "auto";
  const qc::RegisterScansResult r = qc::RegisterScanFiles(options_);
  ASSERT_TRUE(r.guess.has_value());
  EXPECT_TRUE(testing::PosesNear(r.registration.fixed_from_moving, truth_, 100, 1000));
  const nlohmann::json j = qc::RegisterScansJson(r, options_);
  EXPECT_EQ(j.at("registration").at("evaluations").get<int>(),
            r.registration.evaluations + r.guess->evaluations);
  EXPECT_GT(j.at("initial_guess").at("candidates_scored").get<int>(), 10);
  EXPECT_TRUE(r.plausible) << r.implausible_reason;
  EXPECT_TRUE(j.at("registration").at("plausible").get<bool>());
}

TEST(ImplausibleReason, LowOverlapOrAResidualOfManySpacingsIsNoPose) {
  qc::RegisterScansOptions o;  // at least 25 % overlap, at most 0.75 spacings
  registration::ScanRegistrationResult r;
  r.spacing = 0.001;
  r.overlap_fraction = 0.6;
  r.residual_rms = 0.0003;
  EXPECT_EQ(qc::ImplausibleReason(r, o), "");
  r.overlap_fraction = 0.05;  // the wrong pose that merely touches the other scan
  EXPECT_EQ(qc::ImplausibleReason(r, o),
            "only 5.0 % of the moving surface lies on the fixed one (at least 25.0 % expected)");
  r.overlap_fraction = 0.6;
  r.residual_rms = 0.002;
  EXPECT_EQ(qc::ImplausibleReason(r, o),
            "the residual RMS is 2.00 sampling spacings (at most 0.75 expected)");
  r.residual_rms = std::nan("");
  EXPECT_NE(qc::ImplausibleReason(r, o), "");
  o.min_overlap_fraction = 0;
  EXPECT_THROW(o.Validate(), InvalidInputError);
}

TEST_F(RegisterScanFiles, RejectsInvalidLevelsAndMissingFiles) {
  options_.registration.levels = {};
  EXPECT_THROW(qc::RegisterScanFiles(options_), InvalidInputError);
  options_.registration.levels = {{8, 1000}, {3, 40000}};
  options_.moving_path = dir_ / "missing.ply";
  EXPECT_THROW(qc::RegisterScanFiles(options_), IoError);
}

}  // namespace
}  // namespace lensqc
