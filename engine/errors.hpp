#pragma once
#include <stdexcept>
#include <string>

namespace granaria {
// Bad input found before or while setting up a run: the message names what and where.
struct InputError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// The simulation became non-physical (blow-up, NaN, particle out of the domain).
// step_related: a smaller time step may cure it (false: a particle flew out of the domain
// at a speed the step resolves, which is the scene's bounds, not the step).
struct RunError : std::runtime_error {
  explicit RunError(const std::string& what, bool step_related = true)
      : std::runtime_error(what), step_related_(step_related) {}
  bool step_related() const { return step_related_; }

 private:
  bool step_related_;
};
}  // namespace granaria
