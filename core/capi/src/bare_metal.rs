//! What a bare-metal static library needs that an operating system's
//! standard library provides elsewhere: the panic handler. The core returns
//! errors rather than panicking; a panic is a defect, and the device halts
//! here (a debugger or the watchdog sees it) rather than running on.

#[panic_handler]
fn halt(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}
