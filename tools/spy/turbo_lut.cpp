// turbo_lut - writes OpenCV's turbo colour map as 256 RGB triples (768
// bytes, index 0 first) to the file named, for the lcm-spy views
// (Pictures.java): the same table src/store/mosaic_preview.cpp draws
// preview.png with, taken from OpenCV at build time rather than copied.
#include <cstdio>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

int main(int argc, char **argv)
{
	if (argc != 2) {
		std::fprintf(stderr, "usage: turbo_lut OUT\n");
		return 2;
	}
	cv::Mat ramp(1, 256, CV_8UC1), lut;
	for (int k = 0; k < 256; k++)
		ramp.at<unsigned char>(0, k) = (unsigned char)k;
	cv::applyColorMap(ramp, lut, cv::COLORMAP_TURBO);
	std::FILE *f = std::fopen(argv[1], "wb");
	if (!f) {
		std::perror(argv[1]);
		return 1;
	}
	for (int k = 0; k < 256; k++) {
		cv::Vec3b c = lut.at<cv::Vec3b>(0, k); // BGR
		unsigned char rgb[3] = { c[2], c[1], c[0] };
		std::fwrite(rgb, 1, 3, f);
	}
	if (std::fclose(f) != 0) {
		std::perror(argv[1]);
		return 1;
	}
	return 0;
}
