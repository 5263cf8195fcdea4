#!/usr/bin/env bash
# Debian packages the tests need: a real browser for the dashboard test (chromium), a PostgreSQL
# server for the migration tests (the tests start a throw-away cluster themselves with initdb +
# pg_ctl on an ephemeral loopback port; see tests/support/pg.py), an MQTT broker for the
# MQTT tests (mosquitto; the tests start their own on a loopback port), and for the node firmware
# (firmware/) the ARM cross compiler with its C library and clang with libFuzzer (its runtime is
# in libclang-rt-14-dev on bookworm). Installs only what is missing, then checks that each one is
# really there.
#
# `bash .ci/system-deps.sh PACKAGE...` handles only the packages named (`make firmware` asks for
# the firmware's).
#
# Exit status: 0 when all of them are present; 1, with one line per missing package on stderr,
# when one could not be installed (not root, no apt-get, the registry unreachable). `.ci/run`
# stops on that; `make test` outside CI (PCC_REQUIRE unset) goes on and those tests skip, each
# saying `missing: <what>` (pytest -rs).
set -u

have_chromium() { command -v chromium >/dev/null 2>&1; }
have_postgresql() { command -v initdb >/dev/null 2>&1 || ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; }
have_mosquitto() { command -v mosquitto >/dev/null 2>&1 || [ -x /usr/sbin/mosquitto ]; }
have_gcc-arm-none-eabi() { command -v arm-none-eabi-gcc >/dev/null 2>&1; }
have_libnewlib-arm-none-eabi() { [ -f /usr/lib/arm-none-eabi/newlib/libc_nano.a ]; }
have_clang() { command -v clang >/dev/null 2>&1; }
have_libclang-rt-14-dev() { ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1; }

FIRMWARE_PACKAGES=(gcc-arm-none-eabi libnewlib-arm-none-eabi clang libclang-rt-14-dev)
PACKAGES=(chromium postgresql mosquitto "${FIRMWARE_PACKAGES[@]}")
if [ $# -gt 0 ]; then
  PACKAGES=("$@")
fi
missing() {
  local out=() p
  for p in "${PACKAGES[@]}"; do "have_$p" || out+=("$p"); done
  echo "${out[@]:-}"
}

need=($(missing))
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "system-deps: installing ${need[*]}"
    log=$(mktemp)
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"; } >"$log" 2>&1; then
      echo "system-deps: apt-get install ${need[*]} failed:" >&2
      tail -n 20 "$log" >&2
    fi
    rm -f "$log"
    # Debian's packages start their own services (PostgreSQL on 5432, mosquitto on 1883); the
    # tests do not use them.
  else
    echo "system-deps: cannot install ${need[*]}: needs root and apt-get" >&2
  fi
fi

still=($(missing))
if [ ${#still[@]} -gt 0 ]; then
  for p in "${still[@]}"; do
    echo "system-deps: error: $p is missing; the tests that need it skip locally and fail under PCC_REQUIRE=all" >&2
  done
  exit 1
fi
echo "system-deps: ${PACKAGES[*]} present"
