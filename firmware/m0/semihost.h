/*
 * semihost.h - ARM semihosting (bkpt 0xAB), for QEMU's -semihosting: exit with a status.
 */
#ifndef FW_SEMIHOST_H
#define FW_SEMIHOST_H

void semihost_exit(int status);

#endif
