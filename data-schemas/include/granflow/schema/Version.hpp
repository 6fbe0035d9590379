#pragma once

namespace granflow {
// "MAJOR.MINOR.PATCH (git <hash>)" of this build; recorded in every file granflow writes.
const char* version();
}  // namespace granflow
