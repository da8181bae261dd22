/*
 * imu.cpp - MPU-6050 register access.  Register numbers are from the MPU-6000/6050
 * register map (RM-MPU-6000A).  Wire's timeout (config.h) turns a stuck bus into a
 * failed read instead of a hung loop.
 */
#include "imu.h"

#include <Arduino.h>
#include <Wire.h>

#include "config.h"

#define REG_SMPLRT_DIV 0x19
#define REG_CONFIG 0x1A
#define REG_GYRO_CONFIG 0x1B
#define REG_ACCEL_CONFIG 0x1C
#define REG_ACCEL_XOUT_H 0x3B
#define REG_PWR_MGMT_1 0x6B
#define REG_WHO_AM_I 0x75
#define WHO_AM_I_MPU6050 0x68
#define PWR_CLKSEL_PLL_X 0x01 /* awake, clocked from the X gyro PLL */
#define N_DATA_BYTES 14       /* accel xyz, temperature, gyro xyz, big-endian */

static int write_reg(uint8_t reg, uint8_t value)
{
    Wire.beginTransmission(IMU_I2C_ADDRESS);
    Wire.write(reg);
    Wire.write(value);
    return Wire.endTransmission() == 0;
}

static int read_regs(uint8_t reg, uint8_t *dst, uint8_t n)
{
    Wire.beginTransmission(IMU_I2C_ADDRESS);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0)
        return 0;
    if (Wire.requestFrom((uint8_t)IMU_I2C_ADDRESS, n, (uint8_t) true) != n)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        dst[i] = (uint8_t)Wire.read();
    return 1;
}

int imu_init(void)
{
    static uint8_t started;
    if (!started) {
        Wire.begin();
        Wire.setClock(IMU_I2C_CLOCK_HZ);
        Wire.setWireTimeout(IMU_I2C_TIMEOUT_US, true);
        started = 1;
    }
    uint8_t who = 0;
    if (!read_regs(REG_WHO_AM_I, &who, 1) || who != WHO_AM_I_MPU6050)
        return 0;
    /* 1 kHz internal rate with the low-pass filter on; divider gives IMU_PERIOD_MS. */
    return write_reg(REG_PWR_MGMT_1, PWR_CLKSEL_PLL_X) &&
           write_reg(REG_CONFIG, IMU_DLPF_CFG) &&
           write_reg(REG_SMPLRT_DIV, (uint8_t)(IMU_PERIOD_MS - 1)) &&
           write_reg(REG_GYRO_CONFIG, (uint8_t)(IMU_GYRO_FS_SEL << 3)) &&
           write_reg(REG_ACCEL_CONFIG, (uint8_t)(IMU_ACCEL_FS_SEL << 3));
}

int imu_read(int16_t raw[6])
{
    uint8_t d[N_DATA_BYTES];
    if (!read_regs(REG_ACCEL_XOUT_H, d, N_DATA_BYTES))
        return 0;
    static const uint8_t offset[6] = {0, 2, 4, 8, 10, 12}; /* skip the temperature */
    for (uint8_t i = 0; i < 6; i++)
        raw[i] = (int16_t)(((uint16_t)d[offset[i]] << 8) | d[offset[i] + 1]);
    return 1;
}
