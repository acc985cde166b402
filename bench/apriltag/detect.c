// The AprilRobotics reference detector (Debian's libapriltag-dev, apriltag 3.x) on binary PGM
// frames, for bench/apriltag/run.sh to compare with our vendored port on the frames
// `lab camera-bench --dump` writes.
//
//   detect [--decimate D] [--max-hamming H] FILE.pgm...
//
// tag36h11 with H bits of correction (default 2), quad_decimate D (default 2), otherwise the
// library's defaults (quad_sigma 0, refine_edges 1, decode_sharpening 0.25), one thread. Prints
// one CSV line `file,tag,hamming,margin` per detection on stdout (no header) and, at the end, the
// median time of apriltag_detector_detect per frame on stderr (`median_ms M frames N`).
//
//   gcc -O2 -I/usr/include/apriltag detect.c -o detect -lapriltag
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <apriltag.h>
#include <tag36h11.h>

// Reads a binary 8-bit PGM (P5, maxval <= 255, comments allowed in the header) into a fresh
// buffer, row after row (stride = width). libapriltag.so exports only apriltag_*/tag* symbols, so the library's
// own PNM reader (in libapriltag-utils) is not used.
static int read_token(FILE *f, char *out, size_t n) {
  int c;
  size_t len = 0;
  for (;;) {
    c = fgetc(f);
    if (c == '#') {
      while (c != '\n' && c != EOF) c = fgetc(f);
    } else if (c == ' ' || c == '\t' || c == '\r' || c == '\n') {
      continue;
    } else {
      break;
    }
  }
  while (c != EOF && c != ' ' && c != '\t' && c != '\r' && c != '\n' && c != '#') {
    if (len + 1 < n) out[len++] = (char)c;
    c = fgetc(f);
  }
  out[len] = 0;
  return len > 0 ? 0 : -1;  // the single whitespace after maxval has been consumed
}

static int read_pgm(const char *path, int *width, int *height, uint8_t **pixels) {
  FILE *f = fopen(path, "rb");
  if (!f) return -1;
  char tok[4][32];
  int ok = 1;
  for (int i = 0; i < 4 && ok; i++) ok = read_token(f, tok[i], sizeof tok[i]) == 0;
  int w = ok ? atoi(tok[1]) : 0, h = ok ? atoi(tok[2]) : 0, maxval = ok ? atoi(tok[3]) : 0;
  if (!ok || strcmp(tok[0], "P5") != 0 || w <= 0 || h <= 0 || maxval <= 0 || maxval > 255) {
    fclose(f);
    return -1;
  }
  uint8_t *buf = malloc((size_t)w * h);
  if (!buf || fread(buf, 1, (size_t)w * h, f) != (size_t)w * h) {
    free(buf);
    fclose(f);
    return -1;
  }
  fclose(f);
  *width = w;
  *height = h;
  *pixels = buf;
  return 0;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static void usage(void) {
  fprintf(stderr, "usage: detect [--decimate D] [--max-hamming H] FILE.pgm...\n");
  exit(2);
}

int main(int argc, char **argv) {
  double decimate = 2.0;
  int max_hamming = 2;
  int first = 1;
  while (first < argc && strncmp(argv[first], "--", 2) == 0) {
    if (strcmp(argv[first], "--") == 0) {
      first++;
      break;
    } else if (strcmp(argv[first], "--decimate") == 0 && first + 1 < argc) {
      decimate = atof(argv[first + 1]);
    } else if (strcmp(argv[first], "--max-hamming") == 0 && first + 1 < argc) {
      max_hamming = atoi(argv[first + 1]);
    } else {
      usage();
    }
    first += 2;
  }
  if (first >= argc || decimate < 1.0 || max_hamming < 0 || max_hamming > 3) usage();

  apriltag_family_t *tf = tag36h11_create();
  apriltag_detector_t *td = apriltag_detector_create();
  apriltag_detector_add_family_bits(td, tf, max_hamming);
  td->quad_decimate = (float)decimate;
  td->quad_sigma = 0.0f;
  td->refine_edges = 1;
  td->decode_sharpening = 0.25;
  td->nthreads = 1;
  td->debug = 0;

  int n = argc - first;
  double *ms = malloc(sizeof(double) * n);
  int frames = 0;
  for (int i = first; i < argc; i++) {
    int w, h;
    uint8_t *pixels;
    if (read_pgm(argv[i], &w, &h, &pixels) != 0) {
      fprintf(stderr, "detect: cannot read %s as a binary 8-bit PGM\n", argv[i]);
      return 1;
    }
    image_u8_t im = {.width = w, .height = h, .stride = w, .buf = pixels};
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    errno = 0;
    zarray_t *detections = apriltag_detector_detect(td, &im);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    if (errno == EAGAIN) {
      fprintf(stderr, "detect: unable to create the detector's thread\n");
      return 1;
    }
    ms[frames++] = (t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) / 1e6;
    for (int k = 0; k < zarray_size(detections); k++) {
      apriltag_detection_t *det;
      zarray_get(detections, k, &det);
      printf("%s,%d,%d,%.3f\n", argv[i], det->id, det->hamming, det->decision_margin);
    }
    apriltag_detections_destroy(detections);
    free(im.buf);
  }
  fflush(stdout);
  qsort(ms, frames, sizeof(double), cmp_double);
  double median = frames % 2 ? ms[frames / 2] : (ms[frames / 2 - 1] + ms[frames / 2]) / 2.0;
  fprintf(stderr, "median_ms %.3f frames %d\n", median, frames);

  free(ms);
  apriltag_detector_destroy(td);
  tag36h11_destroy(tf);
  return 0;
}
