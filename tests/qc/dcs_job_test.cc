// The VCA DCS job-file reader and the frame trace as an outline (issue 30, first part): a
// real-looking job for both eyes, R;L pairs, a single-eye DO, a BOM, CRLF and lone CR, lower-case
// labels, every malformed record naming the file, the line and the label, the refusal of a
// 100 MB file or a 10^6-point trace without holding either, and the outline's geometry.
#include "qc/lens/dcs_job.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <streambuf>
#include <string>
#include <vector>

#include "core/errors.h"
#include "metrology/deviation_field.h"
#include "qc/lens/frame_outline.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

using metrology::PolygonArea;

// R records (10 radii each, 0.01 mm) of an equiangular trace of `n` radii r(angle in radians).
std::string TraceRecords(const std::string& trcfmt, int n, const std::function<double(double)>& r) {
  std::string out = "TRCFMT=" + trcfmt + "\n";
  for (int i = 0; i < n; ++i) {
    out += (i % 10 == 0 ? "R=" : ";") +
           std::to_string(std::lround(100.0 * r(2.0 * M_PI * i / n)));
    if (i % 10 == 9 || i + 1 == n) out += "\n";
  }
  return out;
}

double Ellipse(double a, double b, double t) {
  return a * b / std::hypot(b * std::cos(t), a * std::sin(t));
}

// A job as an LMS writes it for a progressive pair in a 52 x 38 frame: both eyes, a trace each.
std::string RealJob() {
  return "REQ=FIL\n"
         "JOB=ORDER-4711\n"
         "DO=B\n"
         "LMATTYPE=1;1\n"
         "LTYPE=PR;PR\n"
         "LIND=1.600;1.600\n"
         "SPH=-2.25;+1.75\n"
         "CYL=-0.50;-0.75\n"
         "AX=90;5\n"
         "ADD=2.00;2.25\n"
         "PRVM=0.50;0.00\n"
         "PRVA=270;0\n"
         "IPD=31.50;32.00\n"
         "NPD=29.50;30.00\n"
         "SEGHT=22.00;21.50\n"
         "OCHT=22.00;21.50\n"
         "HBOX=52.00;52.00\n"
         "VBOX=38.00;38.00\n"
         "DBL=18.00\n"
         "DIA=70;70\n" +
         TraceRecords("1;360;E;R;F", 360, [](double t) { return Ellipse(26, 19, t); }) +
         TraceRecords("1;360;E;L;F", 360, [](double t) { return Ellipse(26, 19, t); }) +
         "CRC=12345\n";
}

DcsJob Parse(const std::string& text, char eye = 0, const std::string& name = "job.dcs") {
  std::istringstream in(text);
  return ParseDcsJob(in, name, eye);
}

// The message of the InvalidInputError that parsing `text` throws ("" if none is thrown).
std::string ErrorOf(const std::string& text, char eye = 'R') {
  try {
    Parse(text, eye);
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

TEST(DcsJob, ReadsARealLookingJobForEitherEye) {
  const DcsJob r = Parse(RealJob(), 'R');
  EXPECT_EQ(r.job, "ORDER-4711");
  EXPECT_EQ(r.eyes_to_process, "B");
  EXPECT_EQ(r.eye, 'R');
  EXPECT_DOUBLE_EQ(*r.values.sphere_dpt, -2.25);
  EXPECT_DOUBLE_EQ(*r.values.cylinder_dpt, -0.50);
  EXPECT_DOUBLE_EQ(*r.values.axis_deg, 90);
  EXPECT_DOUBLE_EQ(*r.values.addition_dpt, 2.00);
  EXPECT_DOUBLE_EQ(*r.values.prism_dpt, 0.50);
  EXPECT_DOUBLE_EQ(*r.values.prism_base_deg, 270);
  EXPECT_DOUBLE_EQ(*r.values.index, 1.6);
  EXPECT_EQ(*r.values.lens_type_code, "PR");
  EXPECT_EQ(*r.values.lens_type, LensType::kProgressive);
  EXPECT_DOUBLE_EQ(*r.values.distance_pd_mm, 31.5);
  EXPECT_DOUBLE_EQ(*r.values.near_pd_mm, 29.5);
  EXPECT_DOUBLE_EQ(*r.values.segment_height_mm, 22.0);
  EXPECT_DOUBLE_EQ(*r.values.oc_height_mm, 22.0);
  EXPECT_DOUBLE_EQ(*r.values.box_width_mm, 52);
  EXPECT_DOUBLE_EQ(*r.values.box_height_mm, 38);
  EXPECT_DOUBLE_EQ(*r.bridge_mm, 18);
  ASSERT_TRUE(r.values.trace);
  EXPECT_EQ(r.values.trace->eye, 'R');
  EXPECT_EQ(r.values.trace->kind, 'F');
  EXPECT_EQ(r.values.trace->radius_mm.size(), 360u);
  EXPECT_NEAR(r.values.trace->radius_mm[0], 26.0, 0.005);
  EXPECT_NEAR(r.values.trace->radius_mm[90], 19.0, 0.005);
  EXPECT_DOUBLE_EQ(r.values.trace->angle_deg[90], 90.0);
  // REQ, LMATTYPE, DIA and CRC are kept, not used.
  EXPECT_EQ(r.unused_labels, 4u);
  ASSERT_EQ(r.records.front().label, "REQ");
  EXPECT_EQ(r.records.front().line, 1);
  EXPECT_FALSE(r.records.front().used);
  EXPECT_EQ(r.records[6].label, "SPH");
  EXPECT_EQ(r.records[6].line, 7);
  EXPECT_TRUE(r.records[6].used);
  EXPECT_TRUE(r.notes.empty());

  const DcsJob l = Parse(RealJob(), 'L');
  EXPECT_EQ(l.eye, 'L');
  EXPECT_DOUBLE_EQ(*l.values.sphere_dpt, 1.75);
  EXPECT_DOUBLE_EQ(*l.values.axis_deg, 5);
  EXPECT_DOUBLE_EQ(*l.values.addition_dpt, 2.25);
  EXPECT_DOUBLE_EQ(*l.values.prism_dpt, 0.0);
  EXPECT_DOUBLE_EQ(*l.values.segment_height_mm, 21.5);
  ASSERT_TRUE(l.values.trace);
  EXPECT_EQ(l.values.trace->eye, 'L');
  // DO=B names both eyes: one must be asked.
  EXPECT_NE(ErrorOf(RealJob(), 0).find("job.dcs:3: DO: 'B' names both eyes"), std::string::npos)
      << ErrorOf(RealJob(), 0);
}

TEST(DcsJob, ReadsAFileAndNamesItInMessages) {
  const auto dir = testing::ScratchDir();
  const auto path = dir / "ORDER-4711.dcs";
  std::ofstream(path, std::ios::binary) << RealJob();
  EXPECT_EQ(ReadDcsJob(path, 'L').job, "ORDER-4711");
  std::ofstream(path, std::ios::binary) << "JOB=1\nSPH=abc\n";
  try {
    ReadDcsJob(path, 'R');
    FAIL() << "no error";
  } catch (const InvalidInputError& e) {
    EXPECT_EQ(std::string(e.what()), path.string() + ":2: SPH: 'abc' is not a number");
  }
  EXPECT_THROW(ReadDcsJob(dir / "missing.dcs", 'R'), IoError);
}

TEST(DcsJob, ASingleEyeDoNamesTheEyeAndOneValueIsForBothEyes) {
  const std::string text =
      "JOB=77\nDO=L\nSPH=-1.00\nCYL=-0.25\nAX=180\nLTYPE=SV\n" +
      TraceRecords("1;100;E;L;F", 100, [](double) { return 24.0; });
  const DcsJob job = Parse(text);
  EXPECT_EQ(job.eye, 'L');
  EXPECT_DOUBLE_EQ(*job.values.sphere_dpt, -1.0);
  EXPECT_DOUBLE_EQ(*job.values.axis_deg, 180);
  EXPECT_EQ(*job.values.lens_type, LensType::kSingleVision);
  EXPECT_FALSE(job.values.addition_dpt);  // absent, not zero
  ASSERT_TRUE(job.values.trace);
  EXPECT_EQ(Parse(text, 'l').eye, 'L');
  EXPECT_EQ(ErrorOf(text, 'R'),
            "job.dcs:2: DO: the job processes the left eye only; the right eye was asked");
  EXPECT_EQ(ErrorOf("SPH=1\n", 0), "job.dcs: no eye asked (R or L) and no DO record naming one");
}

TEST(DcsJob, ByteOrderMarkLineEndsBlankLinesAndLowerCaseLabels) {
  std::string lf = RealJob();
  std::string crlf, cr;
  for (char c : lf) {
    crlf += c == '\n' ? std::string("\r\n") : std::string(1, c);
    cr += c == '\n' ? '\r' : c;
  }
  std::string lower = "sph=-2.25;+1.75\r\n\r\n  \r\nax = 90;5\r\ntrcfmt=1;4;e;r;f\r\nr=2500;2500;2500;2500\r\n";
  for (const std::string& text : {"\xEF\xBB\xBF" + crlf, cr, "\n\n" + lf + "\n\n"}) {
    const DcsJob j = Parse(text, 'L');
    EXPECT_DOUBLE_EQ(*j.values.sphere_dpt, 1.75);
    EXPECT_EQ(j.job, "ORDER-4711");
    ASSERT_TRUE(j.values.trace);
    EXPECT_EQ(j.values.trace->radius_mm.size(), 360u);
    EXPECT_EQ(j.unused_labels, 4u);
  }
  EXPECT_EQ(Parse("\xEF\xBB\xBF" + crlf, 'R').records.front().label, "REQ");  // no BOM in it
  const DcsJob low = Parse("\xEF\xBB\xBF" + lower, 'R');
  EXPECT_DOUBLE_EQ(*low.values.sphere_dpt, -2.25);
  EXPECT_DOUBLE_EQ(*low.values.axis_deg, 90);
  ASSERT_TRUE(low.values.trace);
  EXPECT_EQ(low.values.trace->radius_mm.size(), 4u);
  EXPECT_EQ(low.records[0].label, "sph");  // kept as written
  EXPECT_EQ(low.records[1].line, 4);       // blank lines counted
  // Line numbers in messages count CR, LF and CRLF alike.
  EXPECT_EQ(ErrorOf("JOB=1\r\rSPH=x\r\n"), "job.dcs:3: SPH: 'x' is not a number");
}

TEST(DcsJob, AnRLPairWithoutTheEyeAskedIsAnError) {
  EXPECT_EQ(ErrorOf("JOB=1\nSPH=;-1.00\n", 'R'),
            "job.dcs:2: SPH: the R;L pair ';-1.00' has no value for the right eye");
  EXPECT_EQ(ErrorOf("JOB=1\nADD=2.00;?\n", 'L'),
            "job.dcs:2: ADD: the R;L pair '2.00;?' has no value for the left eye");
  EXPECT_DOUBLE_EQ(*Parse("SPH=;-1.00\n", 'L').values.sphere_dpt, -1.0);
  EXPECT_FALSE(Parse("SPH=?\n", 'L').values.sphere_dpt);  // one unknown value: none for either
  // The other eye's half of a pair is checked too.
  EXPECT_EQ(ErrorOf("SPH=-1.00;+1.2.5\n", 'R'), "job.dcs:1: SPH: '+1.2.5' is not a number");
}

TEST(DcsJob, MalformedRecordsNameTheFileTheLineAndTheLabel) {
  const std::string trace4 = "TRCFMT=1;4;E;R;F\nR=2500;2500;2500;2500\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"JOB=1\nSPH=+1.2.5\n", "job.dcs:2: SPH: '+1.2.5' is not a number"},
      {"SPH=-35.00\n", "job.dcs:1: SPH: '-35.00' is outside -30..30 D"},
      {"CYL=-16\n", "job.dcs:1: CYL: '-16' is outside -15..15 D"},
      {"AX=181;90\n", "job.dcs:1: AX: '181' is outside 0..180 degrees"},
      {"ADD=5.50\n", "job.dcs:1: ADD: '5.50' is outside 0..5 D"},
      {"LIND=2.5\n", "job.dcs:1: LIND: '2.5' is outside 1.4..2"},
      {"LIND=1,6\n", "job.dcs:1: LIND: '1,6' is not a number"},
      {"SPH=+-1\n", "job.dcs:1: SPH: '+-1' is not a number"},
      {"SPH=1;2;3\n", "job.dcs:1: SPH: '1;2;3' is not a value or an R;L pair"},
      {"SPH=1\nJOB=2\nsph=2\n", "job.dcs:3: sph: given twice (first on line 1)"},
      {"JOB=1\nthis is no record\n", "job.dcs:2: 'this is no record' is not a LABEL=value record"},
      {"=5\n", "job.dcs:1: '=5' is not a LABEL=value record"},
      {"DO=X\n", "job.dcs:1: DO: 'X' is not R, L, B or N"},
      {"DBL=55\n", "job.dcs:1: DBL: '55' is outside 0..40 mm"},
      {"R=2500\n", "job.dcs:1: R: trace values without a TRCFMT record before them"},
      {"TRCFMT=1;4;E;R;F\nR=2500;7000;2500;2500\n",
       "job.dcs:2: R: radius 70.00 mm ('7000') is outside 5..60 mm"},
      {"TRCFMT=1;4;E;R;F\nR=2500;400;2500;2500\n",
       "job.dcs:2: R: radius 4.00 mm ('400') is outside 5..60 mm"},
      {"JOB=1\nTRCFMT=1;5;E;R;F\nR=2500;2500\nR=2500;2500\nDBL=18\n",
       "job.dcs:2: TRCFMT: 5 radii declared, 4 given"},
      {"TRCFMT=1;4;E;R;F\nR=2500;2500;2500;2500\nR=2500\n",
       "job.dcs:3: R: more radii than the 4 TRCFMT declares on line 1"},
      {"TRCFMT=4;512;E;R;F\n", "job.dcs:1: TRCFMT: format '4' is not read (only format 1: ASCII "
                               "radii in 0.01 mm)"},
      {"TRCFMT=1;4;X;R;F\n", "job.dcs:1: TRCFMT: 'X' is neither E (equal angles) nor U (angles given)"},
      {"TRCFMT=1;4;E;Q;F\n", "job.dcs:1: TRCFMT: 'Q' is not an eye (R, L or B)"},
      {"TRCFMT=1;4.5;E;R;F\n", "job.dcs:1: TRCFMT: '4.5' is not a count of 3 or more radii"},
      {"TRCFMT=1;4\n", "job.dcs:1: TRCFMT: '1;4' is not format;count;E|U;R|L|B[;F|P|D]"},
      {"TRCFMT=1;4;U;R;F\nR=2500;2500;2500;2500\nA=0;9000;9000;27000\n",
       "job.dcs:3: A: angle 90.00 degrees ('9000') is not in [0, 360) and above the one before"},
      {"TRCFMT=1;4;U;R;F\nR=2500;2500;2500;2500\n",
       "job.dcs:1: TRCFMT: 4 angles declared (U), 0 given"},
      {"TRCFMT=1;4;U;R;F\nR=2500;2500;2500;2500\nA=0;100;200;300\n",
       "job.dcs:1: TRCFMT: the angles leave a gap of 357.00 degrees: the trace does not go round "
       "its centre"},
      {trace4 + "A=0;1;2;3\n",
       "job.dcs:3: A: angles for a trace of equal angles (E) on line 1"},
      {trace4 + trace4, "job.dcs:3: TRCFMT: a second trace for the right eye (the first on line 1)"},
  };
  for (const auto& [text, message] : cases) EXPECT_EQ(ErrorOf(text), message) << text;
}

// An endless stream: `head` once, then `body` repeated for ever; counts the bytes it served.
class EndlessBuf : public std::streambuf {
 public:
  EndlessBuf(std::string head, std::string body) : head_(std::move(head)), body_(std::move(body)) {
    while (chunk_.size() < (1u << 16)) chunk_ += body_;
  }
  size_t served = 0;

 protected:
  int_type underflow() override {
    std::string& next = first_ ? head_ : chunk_;
    first_ = false;
    setg(next.data(), next.data(), next.data() + next.size());
    served += next.size();
    return traits_type::to_int_type(next[0]);
  }

 private:
  std::string head_, body_, chunk_;
  bool first_ = true;
};

// The message of the InvalidInputError that reading the stream `buf` throws ("" if none).
std::string StreamError(std::streambuf& buf, const std::string& name) {
  std::istream in(&buf);
  try {
    ParseDcsJob(in, name, 'R');
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

TEST(DcsJob, A100MegabyteFileOrAMillionPointsAreRefusedWithoutHoldingThem) {
  // A sparse file of 100 MB: refused by its size, before a byte is read.
  const auto dir = testing::ScratchDir();
  const auto big = dir / "big.dcs";
  std::ofstream(big, std::ios::binary) << "JOB=1\n";
  std::filesystem::resize_file(big, 100ull << 20);
  try {
    ReadDcsJob(big, 'R');
    FAIL() << "no error";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("more than the 16 MiB a DCS job file may be"),
              std::string::npos) << e.what();
  }
  // An endless stream: read no further than the limit.
  EndlessBuf endless("JOB=1\r\n", "REM=an endless job file\r\n");
  EXPECT_EQ(StreamError(endless, "pipe"),
            "pipe: more than the 16 MiB a DCS job file may be; read no further");
  EXPECT_LT(endless.served, kDcsMaxBytes + (1u << 17));
  // 10^6 points declared: refused at the TRCFMT record.
  EXPECT_EQ(ErrorOf("TRCFMT=1;1000000;E;R;F\nR=2500\n"),
            "job.dcs:1: TRCFMT: 1000000 radii, more than the 100000 lensqc reads");
  // An endless trace from a stream: the stream is read (up to the limit) before its records are
  // interpreted, so the limit refuses it; from a file of 10^6 points given for 1000 declared, the
  // first radius too many.
  EndlessBuf radii("TRCFMT=1;1000;E;R;F\n", "R=2500;2500;2500;2500;2500;2500;2500;2500;2500;2500\n");
  EXPECT_EQ(StreamError(radii, "many"),
            "many: more than the 16 MiB a DCS job file may be; read no further");
  EXPECT_LT(radii.served, kDcsMaxBytes + (1u << 17));
  // More than 400 000 records (1.6 MB of them): refused at the first one too many.
  std::string records;
  for (size_t i = 0; i <= kDcsMaxRecords; ++i) records += "X=1\n";
  EXPECT_EQ(ErrorOf(records), "job.dcs:400001: more than 400000 records: not a job file lensqc reads");
  const std::string million = TraceRecords("1;1000;E;R;F", 1000000, [](double) { return 25.0; });
  EXPECT_EQ(ErrorOf(million), "job.dcs:102: R: more radii than the 1000 TRCFMT declares on line 1");
}

TEST(DcsTrace, BothEyesFromOneTraceAndUnequalAngles) {
  // B: the right eye's shape as given, the left eye's its mirror image (x -> -x).
  const std::string b = "DO=B\nTRCFMT=1;4;U;B;F\nR=3000;2000;2500;2000\nA=0;9000;18000;27000\n";
  const DcsJob r = Parse(b, 'R'), l = Parse(b, 'L');
  ASSERT_TRUE(r.values.trace && l.values.trace);
  EXPECT_FALSE(r.values.trace->equiangular);
  EXPECT_FALSE(r.values.trace->mirrored);
  EXPECT_TRUE(l.values.trace->mirrored);
  const auto pr = TracePolygon(*r.values.trace), pl = TracePolygon(*l.values.trace);
  ASSERT_EQ(pl.size(), 4u);
  EXPECT_NEAR(pr[0].x(), 30, 1e-9);  // the right eye's nasal radius at +x
  EXPECT_NEAR(pl[0].x(), 25, 1e-9);  // the left's trace starts at 0 degrees: the mirrored 180
  EXPECT_NEAR(pl[2].x(), -30, 1e-9); // the left eye's nasal side at -x
  EXPECT_NEAR(PolygonArea(pl), PolygonArea(pr), 1e-9);
  // A trace for one eye only: the other eye has none, and a note says so.
  const DcsJob other = Parse("TRCFMT=1;4;E;R;F\nR=2500;2500;2500;2500\n", 'L');
  EXPECT_FALSE(other.values.trace);
  ASSERT_EQ(other.notes.size(), 1u);
  EXPECT_EQ(other.notes[0], "the job's frame trace is for the right eye only: the left eye has no outline");
  // A REM record between R records does not end the dataset; a trailing ';' is no radius.
  EXPECT_EQ(Parse("TRCFMT=1;4;E;R;F\nR=2500;2500;\nREM=x\nR=2500;2500\n", 'R')
                .values.trace->radius_mm.size(), 4u);
  // An LTYPE lensqc has no type for is kept, with a note.
  const DcsJob bi = Parse("LTYPE=BI;BI\n", 'R');
  EXPECT_EQ(*bi.values.lens_type_code, "BI");
  EXPECT_FALSE(bi.values.lens_type);
  EXPECT_EQ(bi.notes.size(), 1u);
}

TEST(DcsJob, TheFuzzSeedsAreTheJobsTheyStandFor) {
  const auto dir = testing::SourceDir() / "tests/fuzz/corpus/dcs_job";
  const DcsJob both = ReadDcsJob(dir / "both_eyes.dcs", 'L');
  EXPECT_DOUBLE_EQ(*both.values.sphere_dpt, 1.75);
  EXPECT_EQ(both.values.trace->radius_mm.size(), 100u);
  const DcsJob single = ReadDcsJob(dir / "single_eye_bom_lf.dcs");
  EXPECT_EQ(single.eye, 'L');
  EXPECT_EQ(single.values.trace->radius_mm.size(), 36u);
  const DcsJob u = ReadDcsJob(dir / "unequal_angles_b_cr.dcs", 'L');
  EXPECT_TRUE(u.values.trace->mirrored);
  EXPECT_EQ(u.values.trace->kind, 'P');
  EXPECT_THROW(ReadDcsJob(dir / "malformed.dcs", 'R'), InvalidInputError);
}

DcsTrace Equiangular(int n, const std::function<double(double)>& r) {
  DcsTrace t;
  for (int i = 0; i < n; ++i) {
    t.angle_deg.push_back(360.0 * i / n);
    t.radius_mm.push_back(r(2.0 * M_PI * i / n));
  }
  return t;
}

TEST(Outline, ACircleOfRadius25HasItsAreaWithinHalfAPercent) {
  const DcsTrace circle = Equiangular(360, [](double) { return 25.0; });
  const Outline bare = PlaceOutline(circle, {Vec2::Zero(), Vec2::Zero(), 0.0});
  EXPECT_NEAR(bare.AreaMm2() / (M_PI * 25 * 25), 1.0, 0.005);
  const Outline grown = PlaceOutline(circle, {});  // the default margin: 1 mm
  EXPECT_DOUBLE_EQ(grown.edge_margin_mm, 1.0);
  EXPECT_NEAR(grown.AreaMm2() / (M_PI * 26 * 26), 1.0, 0.005);
  // Read from a job file: the same.
  const DcsJob job = Parse(TraceRecords("1;360;E;R;F", 360, [](double) { return 25.0; }), 'R');
  EXPECT_NEAR(PolygonArea(TracePolygon(*job.values.trace)) / (M_PI * 625), 1.0, 0.005);
}

// A 50 x 30 mm rectangle with its corners rounded by 3 mm, as a frame's trace.
double RoundedRectangle(double t) {
  const double c = std::abs(std::cos(t)), s = std::abs(std::sin(t));
  const double a = 25, b = 15, k = 3;
  double r = std::min(c > 1e-12 ? a / c : 1e9, s > 1e-12 ? b / s : 1e9);
  // Inside the corner square the ray meets the corner's circle about (a - k, b - k).
  const Vec2 d(c, s), o(a - k, b - k);
  if (r * c > a - k && r * s > b - k) {
    const double p = d.dot(o), q = o.squaredNorm() - k * k;
    r = p + std::sqrt(p * p - q);
  }
  return r;
}

TEST(Outline, ARectangleIshTraceItsAreaAndWhatLiesInside) {
  const DcsTrace rect = Equiangular(1440, RoundedRectangle);
  const double area = 50.0 * 30.0 - (4.0 - M_PI) * 9.0;
  const Outline o = PlaceOutline(rect, {Vec2(2, -1), Vec2::Zero(), 0.0});
  EXPECT_NEAR(o.AreaMm2() / area, 1.0, 0.005);
  EXPECT_TRUE(o.Contains(Vec2(2, -1)));
  EXPECT_TRUE(o.Contains(Vec2(2 + 24.5, -1 + 14.5 - 3)));
  EXPECT_FALSE(o.Contains(Vec2(2 + 25.5, -1)));
  EXPECT_FALSE(o.Contains(Vec2(2 + 24.8, -1 + 14.8)));  // cut off by the rounded corner
  // Grown by 1 mm: radially, so the long sides move out by 1 mm where the radius is normal to
  // them, and the area grows by about the perimeter times the margin.
  const Outline g = PlaceOutline(rect, {Vec2(2, -1), Vec2::Zero(), 1.0});
  EXPECT_TRUE(g.Contains(Vec2(2 + 25.9, -1)));
  EXPECT_TRUE(g.Contains(Vec2(2, -1 + 15.9)));
  EXPECT_FALSE(g.Contains(Vec2(2 + 26.1, -1)));
  EXPECT_GT(g.AreaMm2() - o.AreaMm2(), 0.8 * 155.0);
  EXPECT_LT(g.AreaMm2() - o.AreaMm2(), 1.05 * 160.0);
}

TEST(Outline, PlacedAtTheFittingPositionFromTheJob) {
  const DcsJob r = Parse(RealJob(), 'R'), l = Parse(RealJob(), 'L');
  // (52 + 18) / 2 - 31.5 = 3.5 mm towards the nose (+x for the right eye), 22 - 19 = 3 mm up.
  const auto fr = FittingFromBoxCentre(r), fl = FittingFromBoxCentre(l);
  ASSERT_TRUE(fr && fl);
  EXPECT_NEAR(fr->x(), 3.5, 1e-12);
  EXPECT_NEAR(fr->y(), 3.0, 1e-12);
  EXPECT_NEAR(fl->x(), -3.0, 1e-12);  // 35 - 32, nasal at -x for the left eye
  EXPECT_NEAR(fl->y(), 2.5, 1e-12);
  const Outline o = PlaceOutline(*r.values.trace, {Vec2(1, 2), *fr, 1.0});
  EXPECT_NEAR(o.centre_mm.x(), 1 - 3.5, 1e-9);
  EXPECT_NEAR(o.centre_mm.y(), 2 - 3.0, 1e-9);
  EXPECT_TRUE(o.Contains(Vec2(1, 2)));                 // the fitting point is on the lens
  EXPECT_TRUE(o.Contains(Vec2(1 - 3.5 + 26.5, -1)));   // the nasal edge, grown by 1 mm
  EXPECT_FALSE(o.Contains(Vec2(1 - 3.5 - 27.2, -1)));  // past the temporal edge
  EXPECT_FALSE(FittingFromBoxCentre(Parse("SPH=1\n", 'R')));
}

}  // namespace
}  // namespace lensqc::qc
