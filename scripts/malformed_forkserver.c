/* A fork server for scripts/malformed.sh: runs many `lde` commands without paying LibTorch's
 * start-up each time (~1.6 s of CPU per process on the 2-core VM: the dynamic linker's symbol
 * lookups and LibTorch's operator registration, all before main).
 *
 * One source, two roles:
 *   server  built as a shared object and LD_PRELOADed into lde with LDE_FORKSERVER=SOCKET: it
 *           wraps main(); once the process has finished its static initialisation it listens on
 *           the unix socket SOCKET instead of running the command, and for each client forks a
 *           child that calls lde's real main() with the client's arguments, working directory and
 *           stdin/stdout/stderr. The child is exactly what a fresh `lde ARGS...` is when main()
 *           starts (same binary, same libraries, same static state); only the pid differs.
 *   client  built as an executable (`-DLDE_FORKSERVER_CLIENT`): `client ARGS...` behaves like
 *           `lde ARGS...` for its caller: same exit code, 128+N when the child died of signal N
 *           (what bash reports for a signalled lde), and SIGTERM/SIGINT/SIGHUP (`timeout`) kill
 *           the child. LDE_FORKSERVER_RUSAGE=FILE receives "CPU_SECONDS MAXRSS_KB OVER" of the
 *           child (OVER: 1 if the server killed it for memory).
 *
 * Why C and not the generator's Python: it has to live inside lde's process, before main.
 * Safety nets in the server: every child gets RLIMIT_CPU (LDE_FORKSERVER_CPU_S, default 60 s) and
 * no core files; one whose resident memory passes LDE_FORKSERVER_RSS_MB is killed (and reported);
 * a client that goes away (killed by `timeout -s KILL`) takes its child with it. A child's main()
 * ends with fflush + _exit: LibTorch's static destructors cost 0.3 s of CPU a process
 * (LDE_FORKSERVER_FULL_EXIT=1 runs them).
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

/* Request: [u32 payload bytes] then payload = cwd '\0' arg1 '\0' arg2 '\0' ..., with the client's
 * fds 0, 1, 2 attached (SCM_RIGHTS) to the 4 length bytes. Reply: [i32 pid], later
 * [i32 wait status][i64 user µs][i64 system µs][i64 max RSS kB][i64 1 if killed for memory]. */

static int write_all(int fd, const void* buf, size_t n) {
  const char* p = buf;
  while (n > 0) {
    ssize_t k = write(fd, p, n);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return -1;
    p += k;
    n -= (size_t)k;
  }
  return 0;
}

static int read_all(int fd, void* buf, size_t n) {
  char* p = buf;
  while (n > 0) {
    ssize_t k = read(fd, p, n);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return -1;
    p += k;
    n -= (size_t)k;
  }
  return 0;
}

static int unix_address(const char* path, struct sockaddr_un* a) {
  memset(a, 0, sizeof *a);
  a->sun_family = AF_UNIX;
  if (strlen(path) >= sizeof a->sun_path) return -1;
  strcpy(a->sun_path, path);
  return 0;
}

#ifndef LDE_FORKSERVER_CLIENT
/* ------------------------------------------------------------------------------------------ */
/* Server: LD_PRELOADed into lde. */
#include <dlfcn.h>

typedef int (*main_fn)(int, char**, char**);
static main_fn real_main;

static int threads_now(void) {
  FILE* f = fopen("/proc/self/status", "r");
  char line[256];
  int n = -1;
  if (!f) return -1;
  while (fgets(line, sizeof line, f))
    if (strncmp(line, "Threads:", 8) == 0) n = atoi(line + 8);
  fclose(f);
  return n;
}

/* One client: receive the command, fork, wait (killing the child if the client goes away). */
/* Resident memory of `pid` in kB (from /proc/PID/statm), -1 if unreadable. */
static long rss_kb(pid_t pid) {
  char path[64];
  snprintf(path, sizeof path, "/proc/%d/statm", (int)pid);
  FILE* f = fopen(path, "r");
  long size = 0, resident = -1;
  if (!f) return -1;
  if (fscanf(f, "%ld %ld", &size, &resident) != 2) resident = -1;
  fclose(f);
  return resident < 0 ? -1 : resident * (sysconf(_SC_PAGESIZE) / 1024);
}

static void serve_one(int conn, int listener, char* argv0, long cpu_limit_s, int full_exit,
                      long rss_limit_kb) {
  char cbuf[CMSG_SPACE(3 * sizeof(int))];
  uint32_t len = 0;
  struct iovec iov = {&len, sizeof len};
  struct msghdr msg = {0};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = cbuf;
  msg.msg_controllen = sizeof cbuf;
  if (recvmsg(conn, &msg, MSG_WAITALL) != (ssize_t)sizeof len) return;
  struct cmsghdr* c = CMSG_FIRSTHDR(&msg);
  if (!c || c->cmsg_type != SCM_RIGHTS || c->cmsg_len != CMSG_LEN(3 * sizeof(int))) return;
  int fds[3];
  memcpy(fds, CMSG_DATA(c), sizeof fds);
  char* payload = NULL;
  if (len == 0 || len > (1u << 20) || !(payload = malloc(len)) || read_all(conn, payload, len) != 0 ||
      payload[len - 1] != '\0') {
    free(payload);
    for (int i = 0; i < 3; ++i) close(fds[i]);
    return;
  }
  int argc = 1;
  for (uint32_t i = strlen(payload) + 1; i < len; i += strlen(payload + i) + 1) ++argc;
  char** argv = calloc((size_t)argc + 1, sizeof(char*));
  argv[0] = argv0;
  {
    int k = 1;
    for (uint32_t i = strlen(payload) + 1; i < len; i += strlen(payload + i) + 1) argv[k++] = payload + i;
  }
  pid_t pid = fork();
  if (pid == 0) {
    close(listener);
    close(conn);
    for (int i = 0; i < 3; ++i) {
      dup2(fds[i], i);
      if (fds[i] > 2) close(fds[i]);
    }
    signal(SIGPIPE, SIG_DFL);
    struct rlimit cpu = {(rlim_t)cpu_limit_s, (rlim_t)cpu_limit_s + 5};
    setrlimit(RLIMIT_CPU, &cpu);
    struct rlimit core = {0, 0};
    setrlimit(RLIMIT_CORE, &core);
    if (chdir(payload) != 0) _exit(126);
    extern char** environ;
    const int rc = real_main(argc, argv, environ);
    /* LibTorch's static destructors deregister every operator: 0.3 s of CPU per process, more
     * than most commands here. main() has returned, so the command is complete; flush stdio
     * (std::cout and spdlog write through it) and leave. LDE_FORKSERVER_FULL_EXIT=1 runs them. */
    if (full_exit) exit(rc);
    fflush(NULL);
    _exit(rc);
  }
  for (int i = 0; i < 3; ++i) close(fds[i]);
  int32_t p32 = (int32_t)pid;
  write_all(conn, &p32, sizeof p32);
  int status = 0;
  int64_t over_memory = 0;
  struct rusage ru;
  memset(&ru, 0, sizeof ru);
  if (pid > 0) {
    for (;;) {
      pid_t w = wait4(pid, &status, WNOHANG, &ru);
      if (w == pid) break;
      /* A memory blow-up is stopped here rather than by RLIMIT_AS, which would turn it into a
       * bad_alloc that the command may well report as a clean error: it is a failure either way,
       * and must not take the shared machine down. */
      if (rss_limit_kb > 0 && rss_kb(pid) > rss_limit_kb) {
        over_memory = 1;
        kill(pid, SIGKILL);
        wait4(pid, &status, 0, &ru);
        break;
      }
      struct pollfd pf = {conn, POLLIN, 0};
      if (poll(&pf, 1, 20) > 0 && (pf.revents & (POLLHUP | POLLERR | POLLIN))) {
        char b;
        if (recv(conn, &b, 1, MSG_DONTWAIT | MSG_PEEK) == 0 || (pf.revents & (POLLHUP | POLLERR))) {
          kill(pid, SIGKILL);  /* the client went away: so does its command */
          wait4(pid, &status, 0, &ru);
          break;
        }
      }
    }
  } else {
    status = 127 << 8;
  }
  int64_t reply[4] = {(int64_t)ru.ru_utime.tv_sec * 1000000 + ru.ru_utime.tv_usec,
                      (int64_t)ru.ru_stime.tv_sec * 1000000 + ru.ru_stime.tv_usec,
                      (int64_t)ru.ru_maxrss, over_memory};
  int32_t s32 = status;
  write_all(conn, &s32, sizeof s32);
  write_all(conn, reply, sizeof reply);
  free(argv);
  free(payload);
}

static int server_main(int argc, char** argv, char** envp) {
  (void)argc;
  (void)envp;
  const char* path = getenv("LDE_FORKSERVER");
  char sock_path[108];
  snprintf(sock_path, sizeof sock_path, "%s", path);
  const char* lim = getenv("LDE_FORKSERVER_CPU_S");
  const long cpu_limit_s = lim ? atol(lim) : 60;
  const int full_exit = getenv("LDE_FORKSERVER_FULL_EXIT") != NULL;
  const char* rss = getenv("LDE_FORKSERVER_RSS_MB");
  const long rss_limit_kb = rss ? atol(rss) * 1024 : 0;
  /* The children must not inherit the server's role (lde launch, for one, execs lde). */
  unsetenv("LDE_FORKSERVER");
  unsetenv("LD_PRELOAD");
  unsetenv("LDE_FORKSERVER_FULL_EXIT");
  unsetenv("LDE_FORKSERVER_CPU_S");
  unsetenv("LDE_FORKSERVER_RSS_MB");
  const int threads = threads_now();
  if (threads != 1) {
    fprintf(stderr, "lde fork server: %d threads before main; fork keeps only one, refusing\n",
            threads);
    return 1;
  }
  signal(SIGPIPE, SIG_IGN);
  int listener = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  struct sockaddr_un a;
  if (listener < 0 || unix_address(sock_path, &a) != 0) {
    perror("lde fork server: socket");
    return 1;
  }
  unlink(sock_path);
  if (bind(listener, (struct sockaddr*)&a, sizeof a) != 0 || listen(listener, 4) != 0) {
    perror("lde fork server: bind");
    return 1;
  }
  fprintf(stderr, "lde fork server: listening on %s (pid %d)\n", sock_path, (int)getpid());
  for (;;) {
    int conn = accept4(listener, NULL, NULL, SOCK_CLOEXEC);
    if (conn < 0) {
      if (errno == EINTR) continue;
      perror("lde fork server: accept");
      return 1;
    }
    serve_one(conn, listener, argv[0], cpu_limit_s, full_exit, rss_limit_kb);
    close(conn);
  }
}

typedef int (*libc_start_main_fn)(main_fn, int, char**, void (*)(void), void (*)(void),
                                  void (*)(void), void*);

int __libc_start_main(main_fn main, int argc, char** argv, void (*init)(void), void (*fini)(void),
                      void (*rtld_fini)(void), void* stack_end) {
  libc_start_main_fn next = (libc_start_main_fn)dlsym(RTLD_NEXT, "__libc_start_main");
  real_main = main;
  main_fn chosen = getenv("LDE_FORKSERVER") ? server_main : main;
  return next(chosen, argc, argv, init, fini, rtld_fini, stack_end);
}

#else
/* ------------------------------------------------------------------------------------------ */
/* Client: stands in for one `lde ARGS...`. */

static volatile pid_t child_pid = 0;

static void on_signal(int sig) {
  if (child_pid > 0) kill(child_pid, SIGKILL);
  signal(sig, SIG_DFL);
  raise(sig);
}

int main(int argc, char** argv) {
  const char* path = getenv("LDE_FORKSERVER");
  if (!path) {
    fprintf(stderr, "lde fork client: LDE_FORKSERVER (the socket) is not set\n");
    return 125;
  }
  char cwd[4096];
  if (!getcwd(cwd, sizeof cwd)) return 125;
  size_t len = strlen(cwd) + 1;
  for (int i = 1; i < argc; ++i) len += strlen(argv[i]) + 1;
  char* payload = malloc(len);
  size_t o = 0;
  memcpy(payload, cwd, strlen(cwd) + 1);
  o = strlen(cwd) + 1;
  for (int i = 1; i < argc; ++i) {
    memcpy(payload + o, argv[i], strlen(argv[i]) + 1);
    o += strlen(argv[i]) + 1;
  }
  signal(SIGTERM, on_signal);
  signal(SIGINT, on_signal);
  signal(SIGHUP, on_signal);
  int s = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  struct sockaddr_un a;
  if (s < 0 || unix_address(path, &a) != 0 || connect(s, (struct sockaddr*)&a, sizeof a) != 0) {
    perror("lde fork client: connect");
    return 125;
  }
  uint32_t l32 = (uint32_t)len;
  int fds[3] = {0, 1, 2};
  char cbuf[CMSG_SPACE(sizeof fds)];
  memset(cbuf, 0, sizeof cbuf);
  struct iovec iov = {&l32, sizeof l32};
  struct msghdr msg = {0};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = cbuf;
  msg.msg_controllen = sizeof cbuf;
  struct cmsghdr* c = CMSG_FIRSTHDR(&msg);
  c->cmsg_level = SOL_SOCKET;
  c->cmsg_type = SCM_RIGHTS;
  c->cmsg_len = CMSG_LEN(sizeof fds);
  memcpy(CMSG_DATA(c), fds, sizeof fds);
  if (sendmsg(s, &msg, 0) != (ssize_t)sizeof l32 || write_all(s, payload, len) != 0) {
    perror("lde fork client: send");
    return 125;
  }
  int32_t pid = 0, status = 0;
  int64_t ru[4];
  if (read_all(s, &pid, sizeof pid) != 0) {
    fprintf(stderr, "lde fork client: no reply from the server\n");
    return 125;
  }
  child_pid = pid;
  if (read_all(s, &status, sizeof status) != 0 || read_all(s, ru, sizeof ru) != 0) {
    fprintf(stderr, "lde fork client: the server went away\n");
    return 125;
  }
  const char* rusage_out = getenv("LDE_FORKSERVER_RUSAGE");
  if (rusage_out) {
    FILE* f = fopen(rusage_out, "w");
    if (f) {
      fprintf(f, "%.3f %lld %lld\n", (double)(ru[0] + ru[1]) / 1e6, (long long)ru[2],
              (long long)ru[3]);
      fclose(f);
    }
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 125;
}
#endif
