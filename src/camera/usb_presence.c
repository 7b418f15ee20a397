/* usb_presence.c - see usb_presence.h.
 *
 * One libusb context of our own (libmesasr has its own; neither disturbs
 * the other). With hot-plug, LIBUSB_HOTPLUG_ENUMERATE makes libusb report
 * the devices already there while the callback is registered, which gives
 * the initial count; later arrivals and departures are delivered from
 * libusb_handle_events_timeout_completed() with a zero timeout, called by
 * the owner when one of libusb's fds is readable. The count, not a flag, is
 * kept so that two matching cameras (one leaving) are told apart from the
 * last one leaving. */
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>
#include <libusb.h>

#include "tofmosaic/camera/usb_presence.h"

struct usbp {
	libusb_context *ctx;
	uint16_t vendor, product;
	bool hotplug;
	libusb_hotplug_callback_handle cb;
	bool cb_registered;
	int count;
	bool reporting;          /* after usbp_new: changes go to event_fn */
	usbp_event_fn event_fn;
	usbp_fd_fn fd_fn;
	void *ud;
};

static void usbp_set_count(struct usbp *p, int n)
{
	bool was = p->count > 0;
	p->count = n < 0 ? 0 : n;
	if (p->reporting && was != (p->count > 0) && p->event_fn)
		p->event_fn(p->count > 0, p->ud);
}

static int LIBUSB_CALL usbp_hotplug_cb(libusb_context *ctx, libusb_device *dev, libusb_hotplug_event ev,
				       void *ud)
{
	struct usbp *p = ud;
	if (ev == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED)
		usbp_set_count(p, p->count + 1);
	else if (ev == LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT)
		usbp_set_count(p, p->count - 1);
	return 0;   /* stay registered */
}

static void LIBUSB_CALL usbp_fd_added(int fd, short events, void *ud)
{
	struct usbp *p = ud;
	if (p->fd_fn)
		p->fd_fn(fd, events, true, p->ud);
}

static void LIBUSB_CALL usbp_fd_removed(int fd, void *ud)
{
	struct usbp *p = ud;
	if (p->fd_fn)
		p->fd_fn(fd, 0, false, p->ud);
}

int usbp_poll(struct usbp *p)
{
	libusb_device **list = NULL;
	ssize_t n = libusb_get_device_list(p->ctx, &list);
	if (n < 0)
		return n == LIBUSB_ERROR_NO_MEM ? -ENOMEM : -EIO;
	int found = 0;
	for (ssize_t i = 0; i < n; i++) {
		struct libusb_device_descriptor d;
		if (libusb_get_device_descriptor(list[i], &d) == 0 && d.idVendor == p->vendor &&
		    d.idProduct == p->product)
			found++;
	}
	libusb_free_device_list(list, 1);
	usbp_set_count(p, found);
	return 0;
}

int usbp_handle_events(struct usbp *p)
{
	struct timeval zero = { 0, 0 };
	return libusb_handle_events_timeout_completed(p->ctx, &zero, NULL) == 0 ? 0 : -EIO;
}

struct usbp *usbp_new(uint16_t vendor, uint16_t product, enum cfg_usb_presence mode, usbp_event_fn event_fn,
		      usbp_fd_fn fd_fn, void *ud, char *err, size_t errlen)
{
	struct usbp *p = calloc(1, sizeof(*p));
	if (!p) {
		snprintf(err, errlen, "usb: out of memory");
		errno = ENOMEM;
		return NULL;
	}
	p->vendor = vendor;
	p->product = product;
	p->event_fn = event_fn;
	p->fd_fn = fd_fn;
	p->ud = ud;
	int rc = libusb_init(&p->ctx);
	if (rc < 0) {
		snprintf(err, errlen, "usb: libusb_init: %s", libusb_strerror(rc));
		p->ctx = NULL;
		goto fail;
	}
	bool can = libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG) != 0;
	if (mode == CFG_USB_HOTPLUG && !can) {
		snprintf(err, errlen, "usb: this libusb has no hot-plug support; use [usb] presence = poll");
		goto fail;
	}
	p->hotplug = can && mode != CFG_USB_POLL;
	if (p->hotplug) {
		/* fds first, so that the owner watches the ones the callback uses */
		const struct libusb_pollfd **fds = libusb_get_pollfds(p->ctx);
		if (!fds) {
			snprintf(err, errlen, "usb: libusb_get_pollfds failed");
			goto fail;
		}
		for (int i = 0; fds[i]; i++)
			usbp_fd_added(fds[i]->fd, fds[i]->events, p);
		libusb_free_pollfds(fds);
		libusb_set_pollfd_notifiers(p->ctx, usbp_fd_added, usbp_fd_removed, p);
		rc = libusb_hotplug_register_callback(p->ctx,
						      LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED |
							      LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT,
						      LIBUSB_HOTPLUG_ENUMERATE, vendor, product,
						      LIBUSB_HOTPLUG_MATCH_ANY, usbp_hotplug_cb, p, &p->cb);
		if (rc != LIBUSB_SUCCESS) {
			snprintf(err, errlen, "usb: registering the hot-plug callback for %04x:%04x: %s", vendor,
				 product, libusb_strerror(rc));
			goto fail;
		}
		p->cb_registered = true;
	} else if (usbp_poll(p) < 0) {
		snprintf(err, errlen, "usb: cannot list the devices on the bus");
		goto fail;
	}
	p->reporting = true;
	return p;
fail:
	usbp_free(p);
	errno = EIO;
	return NULL;
}

void usbp_free(struct usbp *p)
{
	if (!p)
		return;
	if (p->ctx) {
		if (p->cb_registered)
			libusb_hotplug_deregister_callback(p->ctx, p->cb);
		/* libusb_exit closes its fds: the owner drops its watches first */
		const struct libusb_pollfd **fds = p->hotplug ? libusb_get_pollfds(p->ctx) : NULL;
		for (int i = 0; fds && fds[i]; i++)
			usbp_fd_removed(fds[i]->fd, p);
		libusb_free_pollfds(fds);
		libusb_set_pollfd_notifiers(p->ctx, NULL, NULL, NULL);
		libusb_exit(p->ctx);
	}
	free(p);
}

bool usbp_uses_hotplug(const struct usbp *p)
{
	return p->hotplug;
}

bool usbp_present(const struct usbp *p)
{
	return p->count > 0;
}

int usbp_count(const struct usbp *p)
{
	return p->count;
}
