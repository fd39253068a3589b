/* A timer that ends the process with a chosen exit code unless it is disarmed in time
 * (engine_common/exitguard.py). It runs on a thread of its own and needs no Python: the call it
 * guards (a middleware teardown that deadlocked) holds the GIL, so no Python thread could act. */
#include <errno.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef struct {
  struct timespec until;
  int code;
  unsigned gen;
  char msg[1024];
} Arm;

static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cv;
static pthread_once_t once = PTHREAD_ONCE_INIT;
static unsigned gen; /* bumped by every arm and disarm: a timer whose generation is old is void */

static void init(void) {
  pthread_condattr_t a;
  pthread_condattr_init(&a);
  pthread_condattr_setclock(&a, CLOCK_MONOTONIC); /* a wall-clock step must not fire it */
  pthread_cond_init(&cv, &a);
  pthread_condattr_destroy(&a);
}

static void *watch(void *p) {
  Arm *a = p;
  int fire = 0;
  pthread_mutex_lock(&mu);
  while (gen == a->gen) {
    if (pthread_cond_timedwait(&cv, &mu, &a->until) == ETIMEDOUT) {
      fire = gen == a->gen;
      break;
    }
  }
  pthread_mutex_unlock(&mu);
  if (fire) {
    size_t n = strlen(a->msg), off = 0;
    while (off < n) {
      ssize_t w = write(2, a->msg + off, n - off);
      if (w <= 0 && errno != EINTR) break;
      if (w > 0) off += (size_t)w;
    }
    _exit(a->code); /* no atexit handlers, no destructors: they would meet the same deadlock */
  }
  free(a);
  return NULL;
}

/* arm: after `seconds`, write `msg` to stderr and _exit(code); replaces an armed timer.
 * 0 on success, -1 where no thread could be started (the caller falls back). */
int exitguard_arm(double seconds, int code, const char *msg) {
  pthread_once(&once, init);
  Arm *a = calloc(1, sizeof *a);
  if (!a) return -1;
  clock_gettime(CLOCK_MONOTONIC, &a->until);
  const double whole = (double)(long)seconds;
  a->until.tv_sec += (time_t)whole;
  a->until.tv_nsec += (long)((seconds - whole) * 1e9);
  if (a->until.tv_nsec >= 1000000000L) {
    a->until.tv_sec += 1;
    a->until.tv_nsec -= 1000000000L;
  }
  a->code = code;
  strncpy(a->msg, msg ? msg : "", sizeof a->msg - 1);
  pthread_mutex_lock(&mu);
  a->gen = ++gen;
  pthread_cond_broadcast(&cv);
  pthread_mutex_unlock(&mu);
  pthread_attr_t attr;
  pthread_t t;
  pthread_attr_init(&attr);
  pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
  const int rc = pthread_create(&t, &attr, watch, a);
  pthread_attr_destroy(&attr);
  if (rc != 0) {
    free(a);
    return -1;
  }
  return 0;
}

/* disarm: the armed timer, if any, ends without firing */
void exitguard_disarm(void) {
  pthread_once(&once, init);
  pthread_mutex_lock(&mu);
  ++gen;
  pthread_cond_broadcast(&cv);
  pthread_mutex_unlock(&mu);
}
