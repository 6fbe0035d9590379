// The independent generator's truth (IndependentImages.hpp) as TruthScorer's SheetTruth, so the tracker is
// scored on those images exactly as on granflow render's: a disc of radius a px is a particle whose
// cross-section radius and radius are a / px_per_d (d). Kept apart from IndependentImages so that the
// generator itself includes nothing from tracking/.
#pragma once

#include <vector>

#include "IndependentImages.hpp"
#include "granflow/tracking/VirtualSheet.hpp"

namespace granflow::independent {

inline std::vector<tracking::SheetTruth> to_sheet_truth(const Truth& truth, double px_per_d) {
  std::vector<tracking::SheetTruth> out;
  out.reserve(truth.size());
  for (const Disc& d : truth) out.push_back({d.id, d.row, d.col, d.radius / px_per_d, d.radius / px_per_d});
  return out;
}

}  // namespace granflow::independent
