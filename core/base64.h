#pragma once
/// Base64 (RFC 4648, with padding): binary in VTU files and data URIs in HTML reports.
#include <string>

namespace tide {

std::string base64_encode(const std::string& bytes);
/// Decodes `text`, skipping whitespace; IoError on any other character outside the alphabet.
std::string base64_decode(const std::string& text);

}  // namespace tide
