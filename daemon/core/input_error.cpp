#include "daemon/core/input_error.hpp"

namespace stereoflow {

// Anchors the vtable of InputError in one translation unit.
InputError::~InputError() = default;

}  // namespace stereoflow
