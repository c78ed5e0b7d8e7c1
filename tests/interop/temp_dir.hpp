#pragma once
// A scratch directory for the interoperability tests (pty links, sockets, generated configs).

#include <stdlib.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <stdexcept>
#include <string>

namespace r2d::interop {

/// A unique scratch directory, removed on scope exit unless R2D_INTEROP_KEEP is set.
struct TempDir {
    std::filesystem::path path;
    TempDir() {
        std::string pattern =
            (std::filesystem::temp_directory_path() / "r2d-interop-XXXXXX").string();
        if (mkdtemp(pattern.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
        path = pattern;
    }
    ~TempDir() {
        if (std::getenv("R2D_INTEROP_KEEP") != nullptr) {
            std::cerr << "[interop] keeping " << path << '\n';
            return;
        }
        std::error_code ignored;
        std::filesystem::remove_all(path, ignored);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
};

}  // namespace r2d::interop
