/*
 * LD_PRELOAD shim for tests/harden_stress.rs (issue 14): holds the exit race of
 * docs/hardening.md "crash at exit" open on every run instead of 1 in 500.
 *
 * libglvnd (libEGL.so.1, libGLdispatch.so.0) frees a thread's EGL state in a pthread_key
 * destructor when the thread exits, and libEGL's exit-time destructor frees every thread state
 * still listed. The shim wraps the key destructors those two libraries register: a wrapped
 * destructor publishes its pointer and waits (at most WAIT_MS) until libEGL frees that same
 * pointer during exit; libEGL's free of it then lingers LINGER_MS so the worker's destructor
 * runs inside the process. A worker still exiting when main returns frees the block twice
 * (glibc: "double free or corruption (fasttop)"); a worker joined before main returns has run
 * its destructor long before exit, waits in vain, and nothing is freed twice.
 *
 * Stderr lines starting "exit-race:" say what happened; the test reads them.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define WAIT_MS 500
#define LINGER_MS 500
#define MAX_KEYS 4

typedef void (*destr_t)(void *);
static destr_t saved[MAX_KEYS];
static atomic_int nsaved, exiting, freed_at_exit, lingered;
static void *_Atomic pending;

static int from_glvnd(void *addr, int dispatch_too) {
    Dl_info info;
    if (!dladdr(addr, &info) || !info.dli_fname) return 0;
    return strstr(info.dli_fname, "libEGL.so") ||
           (dispatch_too && strstr(info.dli_fname, "libGLdispatch"));
}

static void late(int i, void *p) {
    atomic_store(&pending, p);
    fprintf(stderr, "exit-race: thread key destructor %d deferred\n", i);
    for (int k = 0; k < WAIT_MS / 5 && !atomic_load(&freed_at_exit); k++) usleep(5000);
    fprintf(stderr, "exit-race: thread key destructor %d runs, freed_at_exit=%d\n", i,
            atomic_load(&freed_at_exit));
    saved[i](p);
    atomic_store(&pending, NULL);
}
static void w0(void *p) { late(0, p); }
static void w1(void *p) { late(1, p); }
static void w2(void *p) { late(2, p); }
static void w3(void *p) { late(3, p); }
static const destr_t wrappers[MAX_KEYS] = {w0, w1, w2, w3};

int pthread_key_create(pthread_key_t *key, destr_t d) {
    static int (*real)(pthread_key_t *, destr_t);
    if (!real) real = (int (*)(pthread_key_t *, destr_t))dlsym(RTLD_NEXT, "pthread_key_create");
    if (d && atomic_load(&nsaved) < MAX_KEYS && from_glvnd(__builtin_return_address(0), 1)) {
        int i = atomic_fetch_add(&nsaved, 1);
        saved[i] = d;
        d = wrappers[i];
    }
    return real(key, d);
}

void free(void *p) {
    static void (*real)(void *);
    if (!real) real = (void (*)(void *))dlsym(RTLD_NEXT, "free");
    real(p);
    if (p && atomic_load(&exiting) && p == atomic_load(&pending) &&
        from_glvnd(__builtin_return_address(0), 0) && !atomic_exchange(&lingered, 1)) {
        atomic_store(&freed_at_exit, 1);
        fprintf(stderr, "exit-race: libEGL freed a thread's state at exit\n");
        usleep(LINGER_MS * 1000);
    }
}

static void mark_exit(void) { atomic_store(&exiting, 1); }
__attribute__((constructor)) static void init(void) { atexit(mark_exit); }
