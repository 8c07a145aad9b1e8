// The k-d tree and the parallel loop have one home in core (core/neighbor_index.h,
// core/parallel.h); these names keep the metrology spellings valid for code not yet moved over.
#pragma once

#include "core/neighbor_index.h"
#include "core/parallel.h"

namespace lensqc::metrology {

using lensqc::NeighborIndex;
using lensqc::ParallelFor;

}  // namespace lensqc::metrology
