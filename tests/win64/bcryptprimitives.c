/* Test only, never packed: Wine 8.0 (Debian 12) has no bcryptprimitives.dll, which Windows 10 and later
   ship and Rust's std on Windows imports ProcessPrng from. This stand-in answers it from bcrypt. */
#include <windows.h>
#include <bcrypt.h>

__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T length) {
    return BCryptGenRandom(NULL, data, (ULONG)length, BCRYPT_USE_SYSTEM_PREFERRED_RNG) == 0;
}
