#pragma once
// A Survey as JSON, for the store and the control protocol; lossless for
// every field (NaN as null).

#include <string>

#include "lprcal/survey.h"

namespace lprcal {

std::string survey_to_json(const Survey& survey);
// Throws std::invalid_argument naming the bad field.
Survey survey_from_json(const std::string& text);

}  // namespace lprcal
