/* Timers that end the process with a chosen exit code unless they are disarmed in time
 * (engine_common/exitguard.py). Each runs on a thread of its own and needs no Python: the call
 * it guards (a middleware teardown that deadlocked) holds the GIL, so no Python thread could
 * act. Each arm is its own timer with its own handle, so that teardowns on two threads never
 * cancel each other's bound. */
#include <errno.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef struct Arm {
  struct timespec until;
  int code;
  long id;
  int cancelled;
  struct Arm *next;
  char msg[1024];
} Arm;

static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t cv;
static pthread_once_t once = PTHREAD_ONCE_INIT;
static Arm *armed;   /* the timers whose thread still runs, under mu */
static long last_id;

static void init(void) {
  pthread_condattr_t a;
  pthread_condattr_init(&a);
  pthread_condattr_setclock(&a, CLOCK_MONOTONIC); /* a wall-clock step must not fire it */
  pthread_cond_init(&cv, &a);
  pthread_condattr_destroy(&a);
}

static void unlink_arm(Arm *a) { /* under mu */
  for (Arm **p = &armed; *p; p = &(*p)->next) {
    if (*p == a) {
      *p = a->next;
      return;
    }
  }
}

static void *watch(void *p) {
  Arm *a = p;
  int fire = 0;
  pthread_mutex_lock(&mu);
  while (!a->cancelled) {
    if (pthread_cond_timedwait(&cv, &mu, &a->until) == ETIMEDOUT) {
      fire = !a->cancelled;
      break;
    }
  }
  if (!fire) unlink_arm(a);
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

/* arm: after `seconds`, write `msg` to stderr and _exit(code), unless disarmed with the handle
 * returned (> 0); -1 where no thread could be started (the caller falls back). */
long exitguard_arm(double seconds, int code, const char *msg) {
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
  a->id = ++last_id;
  a->next = armed;
  armed = a;
  const long id = a->id;
  pthread_mutex_unlock(&mu);
  pthread_attr_t attr;
  pthread_t t;
  pthread_attr_init(&attr);
  pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
  const int rc = pthread_create(&t, &attr, watch, a);
  pthread_attr_destroy(&attr);
  if (rc != 0) {
    pthread_mutex_lock(&mu);
    unlink_arm(a);
    pthread_mutex_unlock(&mu);
    free(a);
    return -1;
  }
  return id;
}

/* disarm: the timer of that handle, if it still runs, ends without firing */
void exitguard_disarm(long id) {
  pthread_once(&once, init);
  pthread_mutex_lock(&mu);
  for (Arm *a = armed; a; a = a->next) {
    if (a->id == id) a->cancelled = 1;
  }
  pthread_cond_broadcast(&cv);
  pthread_mutex_unlock(&mu);
}
