/* usb_presence.h - is the camera on the USB bus? Arrivals and departures
 * of one vendor:product, through libusb.
 *
 * Hot-plug callbacks where libusb has them (LIBUSB_CAP_HAS_HOTPLUG), else a
 * bus scan each time the caller asks (usbp_poll, from its timer). Nothing
 * here blocks and nothing runs on a thread of ours: with hot-plug, libusb's
 * file descriptors are handed to the caller (fd_fn) to watch in its event
 * loop, and usbp_handle_events() is called when one is readable; the
 * arrival and departure callbacks run inside it. Library code: no logging. */
#ifndef TOFMOSAIC_USB_PRESENCE_H
#define TOFMOSAIC_USB_PRESENCE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "tofmosaic/common/config.h"

struct usbp;

/* present: the first matching device arrived (true) or the last one left. */
typedef void (*usbp_event_fn)(bool present, void *ud);
/* libusb wants fd watched for events (poll(2) bits) (added), or no more. */
typedef void (*usbp_fd_fn)(int fd, short events, bool added, void *ud);

/* mode: [usb] presence: hotplug (an error where libusb cannot), poll, or
 * auto (hot-plug where it can); off is the caller's (no watch at all). fd_fn is called for every fd already open
 * before this returns. The initial presence is known on return
 * (usbp_present) and not reported through event_fn. NULL with errno set and
 * a sentence in err. */
struct usbp *usbp_new(uint16_t vendor, uint16_t product, enum cfg_usb_presence mode, usbp_event_fn event_fn,
		      usbp_fd_fn fd_fn, void *ud, char *err, size_t errlen);
void usbp_free(struct usbp *p);

bool usbp_uses_hotplug(const struct usbp *p);
bool usbp_present(const struct usbp *p);
/* Matching devices on the bus, as last seen. */
int usbp_count(const struct usbp *p);

/* Hot-plug: handles what libusb has pending, never waits. 0 or -EIO. */
int usbp_handle_events(struct usbp *p);
/* Polling (also allowed with hot-plug): scans the bus now, calls event_fn
 * on a change. 0 or -EIO / -ENOMEM. */
int usbp_poll(struct usbp *p);

#endif
