// What the QC engineer reads in a batch's index.html: the reason of a verdict in words (built
// from the criteria's fields), the thumbnails' colour scale (one for the batch by default, drawn
// with its values), when each lens was checked, lens ids that never wrap, and the filter.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iterator>
#include <limits>

#include "qc/check/figures.h"
#include "qc/check/verdict_text.h"
#include "reports/index_html.h"
#include "test_util.h"

namespace lensqc {
namespace {
namespace fs = std::filesystem;

using testing::Occurrences;
using testing::ReadText;

using qc::CriterionSentence;
using qc::Judge;

TEST(VerdictText, EveryOutcomeOfACriterionInWords) {
  // The example: "rms_um 0.957969 ~ 2 (U 1.04802)".
  EXPECT_EQ(CriterionSentence(Judge("rms_um", 0.957969, 2, 1.04802, 100, 10)),
            "RMS 0.958 \u00b5m within 2 \u00b5m, inside the guard band (U 1.05 \u00b5m): "
            "indeterminate");
  EXPECT_EQ(CriterionSentence(Judge("rms_um", 2.3, 2, 1.05, 100, 10)),
            "RMS 2.3 \u00b5m over 2 \u00b5m, inside the guard band (U 1.05 \u00b5m): "
            "indeterminate");
  EXPECT_EQ(CriterionSentence(Judge("pv_um", 3.1, 10, 0.8, 100, 10)),
            "PV 3.1 \u00b5m within 10 \u00b5m, clear of the guard band (U 0.8 \u00b5m): pass");
  EXPECT_EQ(CriterionSentence(Judge("pv_um", 23.14, 10, 0.8, 100, 10)),
            "PV 23.1 \u00b5m over 10 \u00b5m, beyond the guard band (U 0.8 \u00b5m): fail");
  EXPECT_EQ(CriterionSentence(Judge("mean_sphere_dpt", 0.3125, 0.25, 0.02, 50, 10)),
            "mean sphere deviation (P95) 0.312 D over 0.25 D, beyond the guard band (U 0.02 D): "
            "fail");
  EXPECT_EQ(CriterionSentence(Judge("rms_um", 0.5, 2, 0.1, 3, 10)),
            "RMS not judged (limit 2 \u00b5m): evaluated over 3, needs at least 10: indeterminate");
  // A reference point's criterion and an angle (no space before the degree sign).
  EXPECT_EQ(CriterionSentence(Judge("DRP.axis_error_deg", 3.2, 5, 1, 30, 10)),
            "DRP axis error 3.2\u00b0 within 5\u00b0, clear of the guard band (U 1\u00b0): pass");
  EXPECT_EQ(qc::CriterionLabel("wedge_height_mm"), "wedge height");
  EXPECT_EQ(qc::CriterionUnit("wedge_height_mm"), "mm");
  EXPECT_EQ(qc::ThreeDigits(1234.4), "1234");
  EXPECT_EQ(qc::ThreeDigits(0.00012345), "0.000123");
  EXPECT_EQ(qc::ThreeDigits(std::numeric_limits<double>::quiet_NaN()), "n/a");
}

TEST(VerdictText, ReasonLinesAreTheGatesThenWhatDidNotPass) {
  const qc::Criterion pass = Judge("pv_um", 3.1, 10, 0.8, 100, 10);
  const qc::Criterion band = Judge("rms_um", 0.957969, 2, 1.04802, 100, 10);
  EXPECT_EQ(qc::ReasonLines({}, {pass, pass}),
            std::vector<std::string>{"all 2 criteria pass, clear of their guard bands"});
  EXPECT_EQ(qc::ReasonLines({"registration did not converge: x"}, {pass, band}),
            (std::vector<std::string>{"registration did not converge: x",
                                      CriterionSentence(band)}));
  EXPECT_EQ(qc::ReasonLines({"no criterion enabled"}, {}),
            std::vector<std::string>{"no criterion enabled"});
}

reports::IndexRow Row(const std::string& id, std::optional<Verdict> verdict) {
  reports::IndexRow r;
  r.lens_id = id;
  r.verdict = verdict;
  r.status = "checked";
  r.checked_utc = "2026-12-14T09:30:05Z";
  r.reason_lines = {"first <line>", "second line"};
  r.thumbnail_href = "lenses/" + id + "/thumb.png";
  return r;
}

TEST(IndexHtml, DrawsTheBatchScaleDatesEachLensAndFiltersOffline) {
  const fs::path dir = testing::ScratchDir();
  reports::IndexPage page;
  page.title = "t";
  page.scale = reports::IndexScale{-5, 5, "\u00b5m", reports::Palette::kDiverging};
  page.scale_caption = "one colour scale";
  // The figure columns as the batch gives them, from the figures table.
  for (const qc::FigureSpec* f : qc::FiguresOffered(qc::kInIndex))
    page.figure_columns.push_back({f->Heading(), f->decimals});
  page.rows = {Row("JOB-2026-0001", Verdict::kPass), Row("JOB-2026-0002", Verdict::kFail),
               Row("JOB-2026-0003", Verdict::kPass), Row("X'1", std::nullopt)};
  reports::WriteIndexHtml(page, dir / "index.html");
  const std::string html = ReadText(dir / "index.html");
  // The scale: a gradient of the diverging palette with ticks -4 .. 4 at their places, the unit.
  EXPECT_NE(html.find("<div class=\"scale\"><div class=\"bar\" style=\"background: "
                      "linear-gradient(to right, rgb("),
            std::string::npos);
  EXPECT_NE(html.find("<span style=\"left: 10%\">-4</span>"), std::string::npos) << html;
  EXPECT_NE(html.find("<span style=\"left: 50%\">0</span>"), std::string::npos);
  EXPECT_NE(html.find("<span style=\"left: 90%\">4</span>"), std::string::npos);
  EXPECT_NE(html.find("<span class=\"unit\">\u00b5m</span>"), std::string::npos);
  // Ids never wrap at their hyphens, and are data (escaped) in the cell and the filter's key.
  EXPECT_NE(html.find("td.id { white-space: nowrap; }"), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"pass\" data-id=\"JOB-2026-0001\"><td class=\"id\">"),
            std::string::npos);
  EXPECT_NE(html.find("<tr class=\"not-run\" data-id=\"X&#39;1\">"), std::string::npos);
  // When each was checked, and the reason a line each, escaped.
  EXPECT_NE(html.find("<th>checked (UTC)</th>"), std::string::npos);
  // The statistic by the name the report page and the check's summary line give it.
  EXPECT_NE(html.find("<th>mean sphere dev. P95 (D)</th>"), std::string::npos);
  EXPECT_EQ(Occurrences(html, "<td class=\"checked\">2026-12-14<br>09:30:05</td>"), 4u);
  EXPECT_NE(html.find("<td class=\"verdict\">pass</td><td class=\"reason\"><div>first "
                      "&lt;line&gt;</div><div>second line</div>"),
            std::string::npos);
  // The filter: a box per verdict present with its count, the id field, the script; nothing
  // from the network.
  EXPECT_NE(html.find("value=\"pass\" checked> pass (2)</label>"), std::string::npos);
  EXPECT_NE(html.find("value=\"fail\" checked> fail (1)</label>"), std::string::npos);
  EXPECT_NE(html.find("value=\"not-run\" checked> not run (1)</label>"), std::string::npos);
  EXPECT_EQ(html.find("value=\"indeterminate\""), std::string::npos);
  EXPECT_NE(html.find("<input type=\"search\" id=\"id-filter\""), std::string::npos);
  EXPECT_NE(html.find("row.hidden = !show;"), std::string::npos);
  EXPECT_EQ(html.find("http"), std::string::npos);
  EXPECT_EQ(html.find("<div class=\"bar small\""), std::string::npos);  // no per-lens scales

  // Per-lens scales: no page bar, each thumbnail's range beside it, the highest on top.
  page.scale.reset();
  page.rows[0].thumbnail_scale = reports::IndexScale{-1.25, 1.25, "\u00b5m",
                                                     reports::Palette::kDiverging};
  reports::WriteIndexHtml(page, dir / "per-lens.html");
  const std::string per_lens = ReadText(dir / "per-lens.html");
  EXPECT_EQ(per_lens.find("<div class=\"scale\">"), std::string::npos);
  EXPECT_NE(per_lens.find("<div class=\"ends\"><span>1.25</span><span>\u00b5m</span>"
                          "<span>-1.25</span></div>"),
            std::string::npos);
}

}  // namespace
}  // namespace lensqc
