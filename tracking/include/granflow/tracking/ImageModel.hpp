// What a particle looks like in the images: the image model, chosen by one configuration key
// (`particle: model:`). The feature image (Background.hpp) always shows particles bright on ~0, so the model
// splits into a polarity (which way the raw images go) and a shape (what the detection template and the
// refinement assume):
//   dark_disc    dark flat discs on a bright background (the paper's index-matched laser sheet: the beads
//                block the fluorescent fluid's light; a sphere's cross-section with the sheet is a disc)
//   bright_disc  bright flat discs on a dark background (fluorescent or back-lit beads)
//   bright_spot  bright, centrally peaked spots on a dark background (fluorescence and bright-field colloids
//                imaged below or near the diffraction limit: trackpy's domain)
#pragma once

#include <optional>
#include <string>

namespace granflow::tracking {

enum class Polarity { DarkOnBright, BrightOnDark };
enum class ParticleShape { Disc, Spot };
enum class ImageModel { DarkDisc, BrightDisc, BrightSpot };

inline const char* to_string(ImageModel m) {
  switch (m) {
    case ImageModel::DarkDisc: return "dark_disc";
    case ImageModel::BrightDisc: return "bright_disc";
    case ImageModel::BrightSpot: return "bright_spot";
  }
  return "?";
}
inline std::optional<ImageModel> image_model_from_string(const std::string& s) {
  if (s == "dark_disc") return ImageModel::DarkDisc;
  if (s == "bright_disc") return ImageModel::BrightDisc;
  if (s == "bright_spot") return ImageModel::BrightSpot;
  return std::nullopt;
}
inline Polarity polarity_of(ImageModel m) {
  return m == ImageModel::DarkDisc ? Polarity::DarkOnBright : Polarity::BrightOnDark;
}
inline ParticleShape shape_of(ImageModel m) {
  return m == ImageModel::BrightSpot ? ParticleShape::Spot : ParticleShape::Disc;
}

}  // namespace granflow::tracking
