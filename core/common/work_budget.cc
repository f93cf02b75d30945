#include "core/common/work_budget.h"

namespace locd {

WorkBudget::Scope::Scope(uint64_t units) : outer_(left_ == kUnarmed) {
  if (outer_) left_ = units == kUnarmed ? kUnarmed - 1 : units;
}

WorkBudget::Scope::~Scope() {
  if (outer_) left_ = kUnarmed;
}

}  // namespace locd
