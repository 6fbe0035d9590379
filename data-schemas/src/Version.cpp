#include "granflow/schema/Version.hpp"

#ifndef GRANFLOW_VERSION_STRING
#error "GRANFLOW_VERSION_STRING must be defined by the build"
#endif

namespace granflow {
const char* version() {
  return GRANFLOW_VERSION_STRING;
}
}  // namespace granflow
