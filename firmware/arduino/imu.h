/* imu.h - the MPU-6050 on the screwgun, over I2C (Wire). */
#ifndef GESTURE_IMU_H
#define GESTURE_IMU_H

#include <stdint.h>

/* Wake and configure the sensor; 0 if it does not answer or is not an MPU-6050. */
int imu_init(void);

/* Read one sample: raw[] = ax ay az gx gy gz in sensor LSB; 0 if the transfer failed. */
int imu_read(int16_t raw[6]);

#endif
