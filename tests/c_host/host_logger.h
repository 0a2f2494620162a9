/* The FMI logger every C host in tests/c_host uses: "[instance status] message" on stderr. */
#ifndef BOOMSIM_HOST_LOGGER_H
#define BOOMSIM_HOST_LOGGER_H

#include <stdarg.h>
#include <stdio.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d] ", name ? name : "", (int)status);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#endif
