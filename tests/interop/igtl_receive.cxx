// igtl_receive — an OpenIGTLink client built on the reference library (Debian's
// libopenigtlink-dev), for tests/e2e/test_daemon_igtl.sh: connects, receives COUNT
// TRANSFORM messages with the library's CRC check, prints one line per message and a summary.
//
//   igtl_receive HOST PORT COUNT
//   -> "T DEVICE SEC.NSEC r11 r21 r31 r12 r22 r32 r13 r23 r33 tx ty tz" per TRANSFORM
//   -> "summary transforms N crc_failures K other M"; exit 0 if COUNT were received.
#include <igtlClientSocket.h>
#include <igtlMessageHeader.h>
#include <igtlTransformMessage.h>
#include <igtlTimeStamp.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>

int main(int argc, char **argv)
{
    if (argc != 4) {
        std::fprintf(stderr, "usage: igtl_receive HOST PORT COUNT\n");
        return 2;
    }
    const int port = std::atoi(argv[2]);
    const long want = std::atol(argv[3]);
    igtl::ClientSocket::Pointer sock = igtl::ClientSocket::New();
    if (sock->ConnectToServer(argv[1], port) != 0) {
        std::fprintf(stderr, "igtl_receive: cannot connect to %s:%d\n", argv[1], port);
        return 1;
    }
    long transforms = 0, crc_failures = 0, other = 0;
    igtl::MessageHeader::Pointer hdr = igtl::MessageHeader::New();
    igtl::TimeStamp::Pointer ts = igtl::TimeStamp::New();
    while (transforms + crc_failures < want) {
        hdr->InitPack();
        int r = sock->Receive(hdr->GetPackPointer(), hdr->GetPackSize());
        if (r != hdr->GetPackSize()) {
            std::fprintf(stderr, "igtl_receive: connection closed\n");
            break;
        }
        hdr->Unpack();
        if (std::strcmp(hdr->GetDeviceType(), "TRANSFORM") != 0) {
            sock->Skip(hdr->GetBodySizeToRead(), 0);
            other++;
            continue;
        }
        igtl::TransformMessage::Pointer msg = igtl::TransformMessage::New();
        msg->SetMessageHeader(hdr);
        msg->AllocatePack();
        r = sock->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize());
        if (r != msg->GetPackBodySize()) {
            std::fprintf(stderr, "igtl_receive: short body\n");
            break;
        }
        int c = msg->Unpack(1); // 1 = check the CRC
        if (!(c & igtl::MessageHeader::UNPACK_BODY)) {
            crc_failures++;
            continue;
        }
        igtl::Matrix4x4 m;
        msg->GetMatrix(m);
        msg->GetTimeStamp(ts);
        unsigned int sec = 0, nsec = 0;
        ts->GetTimeStamp(&sec, &nsec);
        std::printf("T %s %u.%09u", msg->GetDeviceName(), sec, nsec);
        for (int col = 0; col < 4; col++)
            for (int row = 0; row < 3; row++)
                std::printf(" %.9g", m[row][col]);
        std::printf("\n");
        transforms++;
    }
    std::printf("summary transforms %ld crc_failures %ld other %ld\n", transforms, crc_failures, other);
    sock->CloseSocket();
    return transforms == want ? 0 : 1;
}
