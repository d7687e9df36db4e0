#pragma once
// Files that are either whole or absent: every artifact is written under a temporary sibling
// name and renamed into place on success, so an interrupted run never leaves a half-written
// file that a later run would trust.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

namespace lungplan::fs {

namespace stdfs = std::filesystem;

// A hidden sibling of `final_path` that keeps its full file name (and so its extension, which
// ITK uses to choose the format): dir/.tmp-<pid>-<n>-<name>.
stdfs::path temp_sibling(const stdfs::path& final_path);

// RAII guard for one artifact: write to path(), then commit(); if never committed, the
// temporary file is removed when the guard goes away.
class AtomicFile {
 public:
  explicit AtomicFile(stdfs::path final_path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  const stdfs::path& path() const { return tmp_; }
  const stdfs::path& final_path() const { return final_; }
  void commit();

 private:
  stdfs::path final_;
  stdfs::path tmp_;
  bool committed_ = false;
  int slot_ = -1;  // in the table of live temporary paths
};

// Told of every file an AtomicFile is about to move into place (its final path), before the move,
// on the committing thread: the driver lists a stage's files in its journal this way, so that a run
// that dies leaves no file of its own that the next run could take for a user's. One observer at a
// time (the driver's, for the stage it runs); empty: none.
using CommitObserver = void (*)(const stdfs::path& final_path);
void set_commit_observer(CommitObserver observer);

void write_text_atomic(const stdfs::path& path, std::string_view text);
std::string read_text(const stdfs::path& path);  // input error naming the file if unreadable
void ensure_dir(const stdfs::path& dir);
// Removes leftovers of interrupted writes (.tmp-* files) in a folder.
void remove_stale_temps(const stdfs::path& dir);

// Every temporary file an AtomicFile has not yet committed or removed, for interrupt(): a signal
// handler may only unlink() paths it already holds, so they live in a fixed table.
void remove_live_temps_signal_safe();
// What an interrupted process says it was doing ("stage 'plan'"), kept for the signal handler.
void set_activity(std::string_view what);
const char* activity_signal_safe();

// An exclusive lock on a workspace (WORKSPACE/.lock, flock) held until the process ends: a second
// run on the same workspace gets a usage error naming the holder (tool, pid, start time).
void lock_workspace(const stdfs::path& workspace, std::string_view tool);

// A folder a stage is about to write: an input error naming it now when nothing can be written
// there (read-only, full), instead of after the stage's work.
void require_writable(const stdfs::path& dir);

// XXH3-64 of a file's bytes, or of a folder's sorted file names and contents.
std::uint64_t hash_path(const stdfs::path& path);
std::uint64_t hash_bytes(std::string_view bytes);
std::string hex64(std::uint64_t value);

}  // namespace lungplan::fs
