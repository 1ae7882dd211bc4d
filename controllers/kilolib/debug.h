/*
 * debug.h for kilotwin: the debugging interfaces of kilolib and of ARGoS-Kilobot, both
 * writing to the module's own log (program_log/module_NN.txt in the run folder).
 *
 * kilolib's (acornejo/kilolib debug.h): printf over the serial cable after debug_init();
 * here printf writes to the log and debug_init does nothing.
 *
 * ARGoS-Kilobot's (ilpincy/argos3-kilobot, control_interface/debug.h): a program fills a
 * debug_info_t struct of its own that ARGoS's loop functions read through shared memory.
 * Here debug_info_create/destroy do nothing and need no struct; debug_info_set(FIELD,
 * VALUE) logs "FIELD = VALUE" each time the value set for FIELD changes (a number; the
 * first set is logged too), debug_info_get(FIELD) gives the last value set (0 before),
 * and debug_print(...) is printf (ARGoS prefixes "[kbUID] "; the log is the module's).
 */
#ifndef KILOTWIN_DEBUG_H
#define KILOTWIN_DEBUG_H

#include <stdio.h>

#include "kilolib.h"

#define debug_init() ((void)0)
#undef printf
#define printf kt_printf

void kt_debug_set(const char *field, double value);
double kt_debug_get(const char *field);

#define debug_info_create() ((void)0)
#define debug_info_destroy() ((void)0)
#define debug_info_set(FIELD, VALUE) kt_debug_set(#FIELD, (double)(VALUE))
#define debug_info_get(FIELD) kt_debug_get(#FIELD)
#define debug_print(...) kt_printf(__VA_ARGS__)

#endif /* KILOTWIN_DEBUG_H */
