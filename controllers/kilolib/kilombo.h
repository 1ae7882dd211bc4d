/*
 * kilombo.h for kilotwin: programs written for the Kilombo simulator compile unchanged.
 *
 * Kilombo (JIC-CSB/kilombo, src/kilombo.h) keeps a program's globals in one struct,
 * registered with REGISTER_USERDATA, and reaches them through mydata, so that its
 * simulator can swap in each robot's copy; on the robot that struct is a plain global.
 * In the twin every module has its own copy of the program's globals, so the robot's
 * meaning is the right one: mydata points at this module's struct. SET_CALLBACK
 * registers Kilombo's simulator hooks (botinfo, reset, json_state, ...); as on the robot
 * it does nothing. SIMULATOR is not defined: a program's simulator-only code (jansson,
 * botinfo) is left out, as when it is built for a Kilobot.
 */
#ifndef KILOTWIN_KILOMBO_H
#define KILOTWIN_KILOMBO_H

#include "kilolib.h"

#define REGISTER_USERDATA(type) \
    type myuserdata;            \
    type *mydata = &myuserdata;

#define SET_CALLBACK(which, callback)

#endif /* KILOTWIN_KILOMBO_H */
