#ifndef DUTY
#define DUTY 0.5 /* fraction of the calibrated duties */
#endif
