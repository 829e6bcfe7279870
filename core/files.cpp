#include "core/files.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "core/error.h"

namespace tide {
namespace {

constexpr std::uint64_t kFnvOffset = 1469598103934665603ull;
constexpr std::uint64_t kFnvPrime = 1099511628211ull;

std::uint64_t fnv1a(std::uint64_t h, const void* data, std::size_t size) {
    auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < size; ++i) h = (h ^ p[i]) * kFnvPrime;
    return h;
}

std::string hex(std::uint64_t h) {
    char buf[17];
    std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
    return buf;
}

void fsync_path(const fs::path& path, int flags) {
    int fd = ::open(path.c_str(), flags);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
}

}  // namespace

void write_file_atomic(const fs::path& path, const std::function<void(std::ostream&)>& writer) {
    fs::path dir = path.parent_path().empty() ? fs::path(".") : path.parent_path();
    fs::path tmp =
        dir / ("." + path.filename().string() + "." + std::to_string(::getpid()) + ".tmp");
    try {
        {
            std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
            if (!out)
                throw IoError(path.string() + ": cannot write (" + std::strerror(errno) + ")");
            writer(out);
            out.flush();
            if (!out) throw IoError(path.string() + ": write failed (disk full or I/O error)");
        }
        fsync_path(tmp, O_RDONLY);
        std::error_code ec;
        fs::rename(tmp, path, ec);
        if (ec) throw IoError(path.string() + ": cannot rename into place: " + ec.message());
        fsync_path(dir, O_RDONLY | O_DIRECTORY);
    } catch (...) {
        std::error_code ignore;
        fs::remove(tmp, ignore);
        throw;
    }
}

void write_text_atomic(const fs::path& path, const std::string& text) {
    write_file_atomic(path, [&](std::ostream& out) { out << text; });
}

std::string read_text_file(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path.string() + ": cannot open for reading");
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

std::string hash_bytes(const void* data, std::size_t size) {
    return hex(fnv1a(kFnvOffset, data, size));
}

std::string hash_string(const std::string& s) { return hash_bytes(s.data(), s.size()); }

std::string hash_file(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw IoError(path.string() + ": cannot open for hashing");
    std::uint64_t h = kFnvOffset;
    char buf[1 << 16];
    while (in) {
        in.read(buf, sizeof buf);
        h = fnv1a(h, buf, std::size_t(in.gcount()));
    }
    return hex(h);
}

fs::path frame_path(const fs::path& dir, const std::string& prefix, int frame,
                    const std::string& ext) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%04d", frame);
    return dir / (prefix + "_" + buf + "." + ext);
}

void ensure_directory(const fs::path& dir) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw IoError(dir.string() + ": cannot create directory: " + ec.message());
}

FileLock::FileLock(const fs::path& path, Mode mode) {
    fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0)
        throw IoError(path.string() + ": cannot open lock file (" + std::strerror(errno) + ")");
    const int operation = mode == Mode::shared ? LOCK_SH | LOCK_NB
                          : mode == Mode::wait ? LOCK_EX
                                               : LOCK_EX | LOCK_NB;
    int status;
    do status = ::flock(fd_, operation);
    while (status != 0 && errno == EINTR);
    if (status != 0) {
        ::close(fd_);
        fd_ = -1;
        throw IoError(path.parent_path().string() +
                      ": another tide process is writing this shot; wait for it to finish or "
                      "choose another --out");
    }
}

FileLock::~FileLock() {
    if (fd_ >= 0) ::close(fd_);  // closing releases the flock
}

}  // namespace tide
