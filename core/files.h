#pragma once
/// File helpers shared by every stage: atomic writes (temporary name + rename, so a killed
/// run never leaves a half-written frame), content hashes for the manifest, frame names.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <ostream>
#include <string>

namespace tide {

namespace fs = std::filesystem;

/// Writes `path` through `writer` into a temporary file in the same directory, flushes it to
/// disk and renames it into place. On any failure the temporary is removed, any previous file
/// at `path` is left untouched, and IoError names the path.
void write_file_atomic(const fs::path& path, const std::function<void(std::ostream&)>& writer);
void write_text_atomic(const fs::path& path, const std::string& text);

std::string read_text_file(const fs::path& path);

/// 64-bit FNV-1a, as 16 hex digits; stable across runs and machines.
std::string hash_bytes(const void* data, std::size_t size);
std::string hash_string(const std::string& s);
/// Hash of a file's contents; IoError if unreadable.
std::string hash_file(const fs::path& path);

/// "dir/prefix_0007.ext": frames are 1-based and zero-padded to 4 digits.
fs::path frame_path(const fs::path& dir, const std::string& prefix, int frame,
                    const std::string& ext);

/// Creates `dir` and its parents, or throws IoError.
void ensure_directory(const fs::path& dir);

/// An advisory lock (flock) on `path`, held while the object lives. The kernel drops it when
/// the process dies, even by SIGKILL, so a lock is never stale.
class FileLock {
  public:
    enum class Mode {
        exclusive,  ///< one holder; IoError at once when anyone else holds it
        shared,     ///< many shared holders; IoError at once when an exclusive holder has it
        wait,       ///< exclusive, waiting for the others (short critical sections)
    };
    explicit FileLock(const fs::path& path, Mode mode = Mode::exclusive);
    ~FileLock();
    FileLock(const FileLock&) = delete;
    FileLock& operator=(const FileLock&) = delete;

  private:
    int fd_ = -1;
};

}  // namespace tide
