// A verdict's reason in a person's words, built from the criteria's fields (never by parsing the
// machine-readable reason of result.json and summary.csv, which stays as it is): what the batch
// index shows per lens, e.g. "RMS 0.958 µm within 2 µm, inside the guard band (U 1.05 µm):
// indeterminate".
#pragma once

#include <string>
#include <vector>

#include "qc/lens/criteria.h"

namespace lensqc::qc {

// The quantity a criterion judges, for people: "PV", "RMS", "mean sphere deviation (P95)",
// "DRP axis error", ...; an unknown name without its unit suffix and with spaces for '_'.
std::string CriterionLabel(const std::string& name);

// The unit of a criterion's value from its name's suffix: "µm" (_um), "mm", "D" (_dpt), "°"
// (_deg), "′" (_arcmin); "" for none.
std::string CriterionUnit(const std::string& name);

// A figure with three significant digits ("0.958", "12.3", "2"), whole numbers from 100 on
// ("1234"), "n/a" when not finite.
std::string ThreeDigits(double v);

// One sentence per criterion with its verdict at the end:
//   pass:          "PV 3.1 µm within 10 µm, clear of the guard band (U 0.8 µm): pass"
//   indeterminate: "RMS 0.958 µm within 2 µm, inside the guard band (U 1.05 µm): indeterminate"
//                  "RMS 2.3 µm over 2 µm, inside the guard band (U 1.05 µm): indeterminate"
//   fail:          "PV 23.1 µm over 10 µm, beyond the guard band (U 0.8 µm): fail"
//   not judged:    "RMS not judged (limit 2 µm): evaluated over 3, needs at least 10:
//                  indeterminate"
std::string CriterionSentence(const Criterion& c);

// The reason of a verdict, one line each: the gates that rule a verdict out (already sentences,
// VerdictGates in check_stages.h) and then every criterion that did not pass; when nothing is in
// the way, "all N criteria pass, clear of their guard bands".
std::vector<std::string> ReasonLines(const std::vector<std::string>& gates,
                                     const std::vector<Criterion>& criteria);

}  // namespace lensqc::qc
